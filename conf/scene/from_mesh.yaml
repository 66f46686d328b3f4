# Scene from a closed triangle mesh (.stl / .obj / .ply):
#   python experiments/optimize.py scene=from_mesh scene.path=obstacles.stl
# Exact signed distance near the surface, propagated further out (torch_demoopt/scene/mesh_sdf.py).
defaults:
  - base_scene
  - _self_

source: mesh
path: null               # required
scale: 1.0               # file units -> metres (0.001 for mm)
obstacles: []
safety_radius: 0.05
obstacle_weight: 100.0
grid_lower: [-0.5, -0.2, -0.06]
grid_upper: [0.5, 0.7, 0.6]
grid_resolution: 96
grid_padding: 0.0
