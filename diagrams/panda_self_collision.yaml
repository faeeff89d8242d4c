# The Franka Panda folds its hand back onto its own shoulder: the goal sits
# beside the upper arm, and the way there that the joints take unchecked
# brings the hand (link 8) onto links 1 and 2.
# With self_collision on, every non-adjacent link pair within the
# activation distance is a pair of the whole-body leaf and of the QP's hard
# clearance rows, and the links stay >= d_min apart; the off run
# (scripts/cell_off_runs.py --off self) lets them touch.
# Units: m, s, rad. README: "Your cell".
duration: 6.0
robot:
  model_url: package://drake_models/franka_description/urdf/panda_arm.urdf
  base_frame: panda_link0
  tool_frame: panda_link8
  tool_offset: [0.0, 0.0, 0.1]
initial:
  q: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [-0.08, 0.08, 0.30], stiffness: 10.0,
                           damping: 6.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: own_links
      node: q
      activation: 0.1
      self_collision: {enabled: true}
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.01, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
