<?xml version="1.0"?>
<!-- A link and a joint sharing a name, as in Z1's gripperStator: "tool" is a link and a fixed joint, "elbow" a link and
     a revolute joint (locked in shared_names.toml). tests/test_robot.py -->
<robot name="shared_names">
  <link name="base"/><link name="upper"/><link name="elbow"/><link name="forearm"/><link name="tool"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="elbow"/><origin xyz="0 0 0.4" rpy="0 0.3 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="elbow"/><child link="forearm"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="forearm"/><child link="tool"/><origin xyz="0.1 0 0.05" rpy="0.2 0 0"/>
  </joint>
</robot>
