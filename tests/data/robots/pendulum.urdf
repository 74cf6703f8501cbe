<?xml version="1.0"?>
<!-- A pendulum: 0.8 kg at 0.5 m below a horizontal pivot (about y), I_yy = 0.002 kg m² about
     the mass centre, viscous damping 0.05 N m s/rad. With gravity g along -z,
     (I_yy + m l²) θ'' = τ − m g l sin θ − 0.05 θ'. -->
<robot name="pendulum">
  <link name="pivot"/>
  <link name="bob">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <joint name="swing" type="continuous">
    <parent link="pivot"/>
    <child link="bob"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
</robot>
