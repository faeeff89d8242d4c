# The paper's sphere task on the Franka Panda: the tool point follows the
# S^2 DS on a sphere within the Panda's reach around two obstacles, tool
# z-axis at the centre. Limits (effort 87/12 N m, velocity, acceleration)
# come from the Panda's URDF. Units: m, s, rad.
duration: 8.0
robot:
  model_url: package://drake_models/franka_description/urdf/panda_arm.urdf
  base_frame: panda_link0
  tool_frame: panda_link8
  tool_offset: [0.0, 0.0, 0.1]
sphere:
  center: [0.55, 0.0, 0.35]
  radius: 0.2
start: {direction: [-1, 1, 1]}
goal: {direction: [-1, -1, 1]}
obstacles:
  - center: {direction: [-1, 0.1, 1.1]}
    radius: 0.03
  - center: {direction: [-0.6, -0.5, 1.3]}
    radius: 0.025
