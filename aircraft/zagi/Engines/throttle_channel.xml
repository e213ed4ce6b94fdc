<?xml version="1.0"?>
<!-- Zero-power placeholder engine. JSBSim creates fcs/throttle-cmd-norm and
     fcs/throttle-pos-norm, and its trim routine drives the throttle, only for
     aircraft with an engine. The Zagi's real thrust comes from the motor +
     propeller table in Systems/propulsion.xml (an external force); this engine
     only provides the throttle channel and adds no force. -->
<electric_engine name="throttle_channel">
  <power unit="WATTS"> 0.0 </power>
</electric_engine>
