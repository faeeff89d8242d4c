# The paper's scenario (diagrams/iiwa_sphere_obstacles.yaml) with its PBDS
# tree spelled out in full: the sphere scene's shorthand (sphere, start,
# goal, obstacles, tasks) expands to exactly this tree, and both files give
# the same metrics. A template for trees of your own (README: "Task trees").
duration: 10.0
time_step: 0.001
control_period: 0.001
initial:
  # the shorthand's start: direction (-1, 1, 1) on the sphere, tool z-axis
  # at the centre
  tool_position: [0.5267949192431123, 0.17320508075688773, 0.6732050807568877]
  tool_axis: [1, -1, -1]
tree:
  root: q
  nodes:
    - name: ee
      parent: q
      manifold: !Euclidean {dim: 3}
      map: !BodyPoint {}            # the tool point (robot.tool_frame, tool_offset)
    - name: s2
      parent: ee
      manifold: !Sphere {center: [0.7, 0.0, 0.5], radius: 0.3}
      map: !SphereRetraction {}
  tasks:
    - !SphereAttractor
      name: attractor
      node: s2
      goal: {direction: [-1, -1, 1]}
      stiffness: 10.0
      damping: 0.0
      weight: 1.0
      potential: geodesic
    - !SphereDamping {name: sphere_damping, node: s2, damping: 5.0, weight: 1.0}
    - !SphereObstacles
      name: obstacles
      node: s2
      obstacles:
        - center: {direction: [-1, 0, 1.1]}
          radius: 0.05
      a: 1.0
      b: 3.0
      weight: 1.0
      length_scale: 1.0
    - !SpringDamper
      name: surface
      node: ee
      map: !SphereSurfaceDistance {center: [0.7, 0.0, 0.5], radius: 0.3}
      stiffness: 400.0
      damping: 40.0
      weight: 100.0
    - !SpringDamper
      name: tool_axis
      node: q
      map: !ToolAxisAlignment {center: [0.7, 0.0, 0.5]}
      stiffness: 100.0
      damping: 20.0
      weight: 0.1
    - !JointLimitBarrier {name: joint_limits, node: q, a: 0.01, b: 2.0, weight: 1.0}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0, weight: 1.0}
qp:
  tracked_node: ee
