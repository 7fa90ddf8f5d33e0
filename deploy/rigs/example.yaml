# The seed's rig (Sakib, Gresham, Woolsey): a 1920x1080 USB PTZ camera (5-50 mm, 3 µm pixels) on the
# gimbal and an Insta360 Air (two 1504x1504 fisheye lenses back to back, 1.0 mm, 2.19 µm pixels).
vehicle: uav1
ptz:
  width: 1920
  height: 1080
  pixel_size_um: 3.0
  focal_min_mm: 5.0
  focal_max_mm: 50.0
omni:
  model: dual_fisheye
  front:
    fx: 456.621
    fy: 456.621
    cx: 751.5
    cy: 751.5
    k: [-0.015, 0.002, 0.0, 0.0]
    width: 1504
    height: 1504
    max_fov_deg: 190
  # back: same as front unless given
  # The front lens looks along the body's forward axis (the gimbal was calibrated to align the axes).
  ypr_deg: [0.0, 0.0, 0.0]
  # The seed measured the PTZ at o_t_p = [12.7, 152, 267] mm in the omni's optical frame; the PTZ
  # centre is the body origin, so the omni sits at -R_bo @ o_t_p in the body (FRD, metres).
  t_bo_m: [-0.267, -0.0127, -0.152]
