# Collision spheres of the KUKA LBR iiwa 14 R820 (iiwa14.urdf in this folder), links 1..7
# and the flange (iiwa_link_ee). 20 spheres.
#
# Centres: generated with tools/fit_spheres.py (spheres along the segment between
# consecutive joint origins, spacing = radius, one sphere on the flange origin); all
# link frames of iiwa14.urdf are parallel to the base at q = 0, so every offset is along z.
#
# Radii: ASSUMED, not measured. The data sheet used for iiwa14.urdf gives link lengths but
# no housing diameters, and no CAD model was used. The radii are estimates of the outer
# half-width of each housing, decreasing from base to wrist as on the real arm: shoulder
# (links 1-2) 0.08 m, elbow (links 3-4) 0.075 m, forearm/wrist (links 5-6) 0.07 m, A7
# housing 0.06 m, flange 0.05 m. The spheres follow the kinematic centre line, so the
# sideways bulges of the A2/A4/A6 housings are covered only where they lie within these
# radii. Check them against the real arm (or add a safety radius in the scene) before
# trusting them near real obstacles.
#
# self_collision.ignore: the A6 wrist. A6's range of +-120 deg (data sheet) is meant to
# be usable, but the centre-line spheres of link 5 and of link 7 / the flange overlap in
# 96 % of uniformly random configurations; that overlap is an artefact of the sphere
# model, so these pairs are not checked.
#
# Regenerate the centres with:
#   python tools/fit_spheres.py torch_demoopt/assets/kuka_iiwa14/iiwa14.urdf \
#     --ee-link iiwa_link_ee --radius 0.07 --link-radius iiwa_link_1=0.08 \
#     --link-radius iiwa_link_2=0.08 --link-radius iiwa_link_3=0.075 \
#     --link-radius iiwa_link_4=0.075 --link-radius iiwa_link_7=0.06 \
#     --link-radius iiwa_link_ee=0.05 --ignore iiwa_link_5 iiwa_link_7 \
#     --ignore iiwa_link_5 iiwa_link_ee -o spheres.yaml
robot: kuka_iiwa14
urdf: iiwa14.urdf
ee_link: iiwa_link_ee
spheres:
  - {link: iiwa_link_1, offset: [0, 0, 0], radius: 0.08}
  - {link: iiwa_link_1, offset: [0, 0, 0.0675], radius: 0.08}
  - {link: iiwa_link_1, offset: [0, 0, 0.135], radius: 0.08}
  - {link: iiwa_link_2, offset: [0, 0, 0], radius: 0.08}
  - {link: iiwa_link_2, offset: [0, 0, 0.0681666667], radius: 0.08}
  - {link: iiwa_link_2, offset: [0, 0, 0.136333333], radius: 0.08}
  - {link: iiwa_link_3, offset: [0, 0, 0], radius: 0.075}
  - {link: iiwa_link_3, offset: [0, 0, 0.0718333333], radius: 0.075}
  - {link: iiwa_link_3, offset: [0, 0, 0.143666667], radius: 0.075}
  - {link: iiwa_link_4, offset: [0, 0, 0], radius: 0.075}
  - {link: iiwa_link_4, offset: [0, 0, 0.0615], radius: 0.075}
  - {link: iiwa_link_4, offset: [0, 0, 0.123], radius: 0.075}
  - {link: iiwa_link_5, offset: [0, 0, 0], radius: 0.07}
  - {link: iiwa_link_5, offset: [0, 0, 0.053875], radius: 0.07}
  - {link: iiwa_link_5, offset: [0, 0, 0.10775], radius: 0.07}
  - {link: iiwa_link_5, offset: [0, 0, 0.161625], radius: 0.07}
  - {link: iiwa_link_6, offset: [0, 0, 0], radius: 0.07}
  - {link: iiwa_link_6, offset: [0, 0, 0.0405], radius: 0.07}
  - {link: iiwa_link_7, offset: [0, 0, 0], radius: 0.06}
  - {link: iiwa_link_ee, offset: [0, 0, 0], radius: 0.05}
self_collision:
  ignore:
    - [iiwa_link_5, iiwa_link_7]
    - [iiwa_link_5, iiwa_link_ee]
