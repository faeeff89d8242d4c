# The iiwa14 reaches an R^3 goal with its tool point while turning the tool
# frame to a full orientation target (tool z-axis down, x-axis along the
# world's y-axis): a smooth point attractor on R^3 and an orientation
# attractor on the frame's rotation (R^9, smooth everywhere). Units: m, s, rad.
duration: 8.0
initial:
  q: [0.0, 0.3, 0.0, -1.4, 0.0, 1.2, 0.0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.45, 0.35, 0.45], stiffness: 10.0,
                       damping: 6.0, potential: soft_norm, length_scale: 0.1}
    - !OrientationAttractor
      name: orientation
      node: q
      target: !Rpy {deg: [180, 0, 90]}
      stiffness: 20.0
      damping: 9.0
      weight: 1.0
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 0.0, damping: 2.0}  # damping only: no pull against the goals
qp:
  tracked_node: ee
