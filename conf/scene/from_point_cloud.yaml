# Scene from a point cloud (.ply / .pcd / .npy), e.g. a depth-camera scan of the table:
#   python experiments/optimize.py scene=from_point_cloud scene.path=my_scan.ply
# A synthetic scan of a preset: python experiments/depth_scan.py \
#   conf/scene/pick_place_d.yaml my_scan.ply
# Occupancy -> fill -> distance transform on the grid below (torch_demoopt/scene/point_cloud.py).
defaults:
  - base_scene
  - _self_

source: point_cloud
path: null               # required
scale: 1.0               # file units -> metres (0.001 for mm)
fill: columns            # columns (camera looking down) | holes (closed scans) | none
obstacles: []
safety_radius: 0.05
obstacle_weight: 100.0
grid_lower: [-0.5, -0.2, -0.06]
grid_upper: [0.5, 0.7, 0.6]
grid_resolution: 128
grid_padding: 0.0
