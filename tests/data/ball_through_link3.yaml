# A ball (r 0.08 m) at 0.4 m/s straight through link 3 of a resting iiwa14
# (its tool held at its own position): within the activation distance alone
# (lookahead 0) the arm, its joints at their velocity bounds, cannot get out
# of the way in time; paired 0.3 s earlier at its speed, it can.
# tests/scenario/test_clearance_saturation.py. Units: m, s, rad.
duration: 2.0
robot:
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_collision.urdf
  base_frame: base
  tool_frame: iiwa_link_7
initial:
  q: [-0.800000, 0.600000, 0.000000, -1.200000, 0.000000, 0.900000, 0.000000]
tree:
  nodes:
    - {name: ee, parent: q, manifold: !Euclidean {dim: 3}, map: !BodyPoint {}}
  tasks:
    - !EuclideanAttractor {name: reach, node: ee, goal: [0.460737, -0.474392, 0.542530], stiffness: 10.0,
                       damping: 6.0, potential: soft_norm, length_scale: 0.15}
    - !WholeBodyObstacles
      name: balls
      node: q
      balls:
        - center: [-0.343816, -0.507097, 0.528781]
          radius: 0.08
          path: !Linear {to: [0.504712, 0.341431, 0.528781], speed: 0.4, start_time: 0.2}
      activation: 0.15
      lookahead: 0.3
      clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 32}
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
