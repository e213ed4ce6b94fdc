<?xml version="1.0"?>
<!-- Initial conditions of scripts/orbit.xml: 60 m above home (BYU's field, at sea level: JSBSim's
     ground and the NED origin of the XML autopilot), heading north at 13 m/s (42.650918635170605 ft/s)
     in level flight. The script trims from here. -->
<initialize name="orbit_init">
  <latitude unit="DEG" type="geodetic"> 40.2338 </latitude>
  <longitude unit="DEG"> -111.6585 </longitude>
  <elevation unit="FT"> 0.0 </elevation>
  <altitude unit="M"> 60.0 </altitude>
  <vt unit="FT/SEC"> 42.650918635170605 </vt>
  <gamma unit="DEG"> 0.0 </gamma>
  <phi unit="DEG"> 0.0 </phi>
  <psi unit="DEG"> 0.0 </psi>
</initialize>
