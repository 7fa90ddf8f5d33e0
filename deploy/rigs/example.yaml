# The seed's rig (Sakib, Gresham, Woolsey): a 1920x1080 USB PTZ camera (5-50 mm, 3 µm pixels) on the
# gimbal and an Insta360 Air (two 1504x1504 fisheye lenses back to back, 1.0 mm, 2.19 µm pixels).
vehicle: uav1
ptz:
  width: 1920
  height: 1080
  pixel_size_um: 3.0
  focal_min_mm: 5.0
  focal_max_mm: 50.0
  # zoom_table: what teleview calibrate ptz writes: the intrinsics at each zoom step (native pixels), used
  # instead of the focal length and pixel size above; dist is recorded, not yet undone.
  # zoom_table:
  # - {zoom_mm: 5.0, fx: 1667.0, fy: 1667.0, cx: 959.5, cy: 539.5, dist: [0, 0, 0, 0, 0]}
  # - {zoom_mm: 50.0, fx: 16667.0, fy: 16667.0, cx: 959.5, cy: 539.5, dist: [0, 0, 0, 0, 0]}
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
  # The back lens's tilt away from exactly behind the front: a rotation vector, degrees (calibrate extrinsics).
  back_tilt_deg: [0.0, 0.0, 0.0]
  # The front lens looks along the body's forward axis (the gimbal was calibrated to align the axes).
  ypr_deg: [0.0, 0.0, 0.0]
  # The seed measured the PTZ at o_t_p = [12.7, 152, 267] mm in the omni's optical frame; the PTZ
  # centre is the body origin, so the omni sits at -R_bo @ o_t_p in the body (FRD, metres).
  t_bo_m: [-0.267, -0.0127, -0.152]
# The onboard service's devices (teleview onboard). Without this section: simulated cameras and gimbal.
onboard:
  ptz:
    type: sim          # sim | v4l2 | gstreamer | replay
    fps: 30
    delay_s: 0.0       # hold frames back (the seed's Δcomp)
    encoding: h264     # h264 | hevc | jpeg
    bitrate_mbps: 4.0  # the most the stream gets; the link controller gives less when the link carries less
    gop_s: 2.0         # a keyframe this often (and whenever the ground asks)
    intra_refresh: false  # true: refresh a column at a time instead of whole keyframes (no spikes)
    preset: ultrafast  # x264's: ultrafast | superfast | veryfast | faster | fast | medium
    keyframe_bpp: 0.2  # a keyframe may take at least this many bits per pixel (the VBV sized to the picture)
    refine_db: 40.0    # a still picture is coded again until the encoder's PSNR of it reaches this (0: never)
    jpeg_quality: 85   # encoding: jpeg
    scale: 1.0         # downscale before encoding
  # ptz: {type: v4l2, device: /dev/video0, width: 1920, height: 1080, fps: 30, fourcc: MJPG}
  # ptz: {type: gstreamer, pipeline: "nvarguscamerasrc ! video/x-raw(memory:NVMM),width=1920,height=1080 ! nvvidconv ! video/x-raw,format=BGRx ! videoconvert ! video/x-raw,format=BGR ! appsink"}
  # ptz: {type: replay, path: flight.mcap, realtime: true}
  omni:
    type: sim
    fps: 15
    bitrate_mbps: 2.0  # the omni fills in: half the PTZ's
    preset: superfast  # 3008x1504 at 2 Mbit/s: 2.5 dB more than ultrafast during a turn, for 40 % more encoding
  gimbal:
    type: mavlink      # mavlink | sim
    endpoint: udp:127.0.0.1:14560
    bind: udp:127.0.0.1:0
    # signing_key_file: /etc/teleview/gimbal.key   # 64 hex digits, or a passphrase (SHA-256, as MAVProxy)
  limits:
    yaw_rate_deg_s: 120
    pitch_rate_deg_s: 120
    pitch_min_deg: -90
    pitch_max_deg: 30
  command_timeout_s: 0.5   # the watchdog stops the gimbal when commands stop
  zoom_mm: 5.0
  command_senders: []      # take gimbal commands only signed by these hosts, e.g. [operator1] (none: anyone)
  command_ca: null         # their CA (null: the --zenoh-config's root_ca_certificate)
  # sim_board: {board: "charuco:9x6,0.04,0.03", distance_m: 1.2}   # sim cameras: a board in the scene (calibrate capture)
  # sim_task: {task: tracking, distance_m: 3.0}   # sim cameras: a study task in the scene (operator --study)
# Each service's own section: its keys are named after the flags that override them (--rate, --http, ...).
operator:                  # teleview operator
  http: 127.0.0.1:8080     # where the page is served
  full_stick_deg_s: 60     # the gimbal rate a full stick or a held arrow key commands (at most onboard.limits)
  vehicles: []             # more vehicles the page can pick, e.g. [uav2, uav3] (--vehicles); the rig's own first
ground:                    # teleview ground
  delay: 0.0               # display delay: frames held until they are this old, s (the paper's condition)
  rate: 60                 # composites per second at most
  size: [1280, 720]
  mode: predictive         # predictive | paper | warp-only | delayed
  look_ahead: 0.03         # predict for the time the operator sees the composite, s
  feed_forward: true       # predict from the gimbal commands the ground hears too
  attitude_trigger: true   # start a composite just after an attitude sample arrives
servo:                     # teleview servo (the robot cell)
  cell: cell1
  robot: {type: sim}       # sim | ur: {type: ur, host: 192.168.1.10}
  vision: stereo           # stereo: poses from the pairs (needs teach) | pose: another's servo/pose
  # teach: teach.yaml
  # calib: stereo.yaml
  camera_mount: [0, 0, 0.05, 0, 0, 0]   # the left camera on the TCP: m, rotation vector in degrees
  controller: smith        # smith | p
  lam: 2.0                 # the set-point time constant, s
  t_d: 2.5                 # the vision dead time the tuning assumes, s
  dead_time: auto          # the predictor model's: auto (each pose's measured age) or seconds
  vision_timeout: 0.5      # stop when no pose came for this long, s
  command_senders: []      # take start/stop only signed by these hosts, e.g. [ground] (none: anyone)
  command_ca: null
stereo_source:             # teleview stereo source
  cell: cell1
  camera: {type: sim}      # sim | v4l2: {type: v4l2, left: /dev/video0, right: /dev/video1, fps: 10}
  vision_delay: 0.0        # publish each pair this long after its capture, s
  quality: 90              # JPEG quality
