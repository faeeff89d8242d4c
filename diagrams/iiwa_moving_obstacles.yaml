# Moving balls against the whole iiwa14 arm: one of radius 0.1 m crosses the
# arm's workspace at 0.3 m/s (back and forth, across the forearm's reach),
# and one sweeps over the tool point while it rests at its goal. The arm
# gives way and returns; the QP's hard clearance rows keep every body
# >= d_min from both. Units: m, s, rad. README: "Whole-body avoidance".
duration: 9.0
robot:
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf
  base_frame: base
  tool_frame: iiwa_link_7
initial:
  q: [-0.8, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.45, 0.3, 0.45], stiffness: 20.0,
                       damping: 8.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: balls
      node: q
      balls:
        # crosses the workspace along x at 0.3 m/s, over the forearm's sweep
        - center: [-0.1, 0.1, 0.95]
          radius: 0.1
          path: !Linear {to: [0.8, 0.1, 0.95], speed: 0.3}
        # sweeps through the resting tool point (goal) along y from t = 3.5 s:
        # at the goal at t = 5.3 s (its far end, y = 1.5, is reached after the run)
        - center: [0.45, -0.25, 0.42]
          radius: 0.1
          path: !Linear {to: [0.45, 1.5, 0.42], speed: 0.3, start_time: 3.5}
      activation: 0.15
      lookahead: 0.3  # s: a moving ball is paired from activation + lookahead x its speed
      a: 1.0
      b: 3.0
      weight: 1.0
      length_scale: 1.0
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
