<?xml version="1.0"?>
<!-- A 2 kg cart on a horizontal rail with viscous damping 0.5 N s/m: m q'' = u - 0.5 q'. -->
<robot name="slider">
  <link name="rail"/>
  <link name="cart">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="x" type="prismatic">
    <parent link="rail"/>
    <child link="cart"/>
    <axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="100" velocity="10"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>
</robot>
