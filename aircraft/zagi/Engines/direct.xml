<?xml version="1.0"?>
<!-- Direct thruster: thrust equals the engine output (zero for throttle_channel). -->
<direct name="Direct">
</direct>
