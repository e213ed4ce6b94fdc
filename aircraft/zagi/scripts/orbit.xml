<?xml version="1.0"?>
<!--
  The Zagi flown by JSBSim alone: the XML autopilot and orbit guidance (aircraft/zagi/systems/ap_*.xml)
  hold a 50 m clockwise orbit about (north 100, east 0) m at 60 m and 13 m/s for 120 s.

  How to fly it (the jsbsim executable of the jsbsim pip package, from the repository root; the
  exact command line is in the usage element below and in docs/aircraft.md). From Python:
  jsbsim.FGFDMExec(repository root), load_script("aircraft/zagi/scripts/orbit.xml"), run_ic(),
  then run() until it returns False. Property contract: docs/aircraft.md.
-->
<runscript name="zagi-xml-autopilot-orbit">
  <description> Trim at 13 m/s and 60 m, engage the XML autopilot in orbit mode, fly 120 s.
    Usage, from the repository root: jsbsim --root=. --script=aircraft/zagi/scripts/orbit.xml </description>
  <use aircraft="zagi" initialize="scripts/orbit_init"/>
  <run start="0" end="120" dt="0.01">

    <event name="trim and set up">
      <description> Trim (longitudinal, as ZagiFDM), capture the trim feed-forwards, set the orbit
        and the home point (the NED origin), start sampling the state. </description>
      <condition> simulation/sim-time-sec ge 0 </condition>
      <set name="simulation/do_simple_trim" value="0"/>
      <set name="ap/capture-trim" value="1"/>
      <set name="ap/sampling" value="1"/>
      <set name="ap/home-lat-deg" value="40.2338"/>
      <set name="ap/home-lon-deg" value="-111.6585"/>
      <set name="ap/home-height-m" value="0"/>
      <set name="ap/mode" value="1"/>
      <set name="ap/orbit-center-north-m" value="100"/>
      <set name="ap/orbit-center-east-m" value="0"/>
      <set name="ap/orbit-radius-m" value="50"/>
      <set name="ap/orbit-direction" value="1"/>
      <set name="ap/altitude-setpoint-m" value="60"/>
      <set name="ap/airspeed-setpoint-mps" value="13"/>
    </event>

    <event name="engage">
      <description> Hand the surfaces and throttle to the XML autopilot (the trim is captured,
        the state sampled). </description>
      <condition> simulation/sim-time-sec ge 0.05 </condition>
      <set name="ap/engaged" value="1"/>
      <notify>
        <property caption="trim elevator (rad)"> ap/trim/elevator-rad </property>
        <property caption="trim throttle"> ap/trim/throttle </property>
        <property caption="trim pitch (rad)"> ap/trim/pitch-rad </property>
      </notify>
    </event>

    <event name="report 60 s">
      <condition> simulation/sim-time-sec ge 60 </condition>
      <notify>
        <property caption="north (m)"> ap/s/north-m </property>
        <property caption="east (m)"> ap/s/east-m </property>
        <property caption="altitude (m)"> ap/s/altitude-m </property>
        <property caption="distance from the orbit centre (m)"> ap/orbit/d </property>
        <property caption="airspeed (m/s)"> ap/airspeed-mps </property>
      </notify>
    </event>

    <event name="report 120 s">
      <condition> simulation/sim-time-sec ge 119.995 </condition>
      <notify>
        <property caption="north (m)"> ap/s/north-m </property>
        <property caption="east (m)"> ap/s/east-m </property>
        <property caption="altitude (m)"> ap/s/altitude-m </property>
        <property caption="distance from the orbit centre (m)"> ap/orbit/d </property>
        <property caption="airspeed (m/s)"> ap/airspeed-mps </property>
      </notify>
    </event>
  </run>
</runscript>
