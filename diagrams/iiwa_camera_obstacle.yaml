# A person's forearm (a capsule) reaches into the iiwa14's cell while the
# arm moves to its goal. The controller is not told about it: it sees it
# only through a simulated depth camera (VTK, 320 x 240 at 30 Hz), whose
# cloud becomes balls of its whole-body obstacle task and clearance rows.
# camera.enabled: false is the "off" run (the cloud not connected).
# Units: m, s, rad. README: "The depth camera".
duration: 8.0
robot:
  # 46 collision spheres: they hold the visual links to 2.4 cm (robot_margin 3 cm)
  model_url: package://drake_models/iiwa_description/urdf/iiwa14_spheres_dense_collision.urdf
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
    - !JointLimitBarrier {name: joint_limits, node: q}
    - !JointPosture {name: posture, node: q, stiffness: 1.0, damping: 5.0}
qp:
  tracked_node: ee
camera:
  enabled: true            # false: the "off" run, the cloud not connected
  sensor:
    name: cell_camera
    width: 320
    height: 240
    fps: 30.0
    X_PB:  # at (1.5, -1.0, 1.3) looking at (0.4, 0.05, 0.5): z forward, x right, y down
      translation: [1.5, -1.0, 1.3]
      rotation: !Rpy {deg: [-117.75, 0.0, 46.33]}
  voxel_size: 0.05
  robot_margin: 0.03
  obstacle_speed: 0.5
  activation: 0.12
  reach: 0.25
  clearance: {enabled: true, k1: 20.0, k2: 100.0, d_min: 0.02, max_pairs: 24}
  unknown_bodies:
    # a forearm reaching in along -x at elbow height, back and forth at 0.3 m/s
    - name: forearm
      radius: 0.045
      length: 0.28
      center: [1.0, 0.1, 0.6]
      axis: [1.0, 0.0, 0.0]
      path: !Linear {to: [0.45, 0.1, 0.6], speed: 0.3, start_time: 0.5}
