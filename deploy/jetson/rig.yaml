# The drone's rig on a Jetson (install as /etc/teleview/rig.yaml): the geometry is deploy/rigs/example.yaml's
# (calibrate your own), the devices are real. teleview onboard --config /etc/teleview/rig.yaml.
vehicle: uav1
ptz:
  width: 1920
  height: 1080
  pixel_size_um: 3.0
  focal_min_mm: 5.0
  focal_max_mm: 50.0
omni:
  model: dual_fisheye
  front: {fx: 456.621, fy: 456.621, cx: 751.5, cy: 751.5, k: [-0.015, 0.002, 0.0, 0.0], width: 1504,
          height: 1504, max_fov_deg: 190}
  ypr_deg: [0.0, 0.0, 0.0]
  t_bo_m: [-0.267, -0.0127, -0.152]
onboard:
  # The PTZ camera on the CSI port, H.264 from the hardware encoder (README.md here: why each setting).
  ptz:
    type: gstreamer
    encoding: h264
    bitrate_mbps: 4.0
    pipeline: >-
      nvarguscamerasrc sensor-id=0 ! video/x-raw(memory:NVMM),width=1920,height=1080,framerate=30/1 !
      nvv4l2h264enc name=encoder bitrate=4000000 control-rate=1 iframeinterval=60 idrinterval=60
      insert-sps-pps=true preset-level=1 maxperf-enable=true num-B-Frames=0 !
      h264parse config-interval=-1 ! video/x-h264,stream-format=byte-stream,alignment=au !
      appsink name=sink max-buffers=4 drop=false sync=false
  # The omni camera on USB (named by 99-teleview-cameras.rules), its MJPEG decoded and coded again as
  # H.264 in the hardware encoder.
  omni:
    type: gstreamer
    encoding: h264
    bitrate_mbps: 2.0
    pipeline: >-
      v4l2src device=/dev/teleview-omni ! image/jpeg,width=3008,height=1504,framerate=15/1 ! nvv4l2decoder mjpeg=1 !
      nvvidconv ! video/x-raw(memory:NVMM),format=NV12 !
      nvv4l2h264enc name=encoder bitrate=2000000 control-rate=1 iframeinterval=30 idrinterval=30
      insert-sps-pps=true preset-level=1 maxperf-enable=true num-B-Frames=0 !
      h264parse config-interval=-1 ! video/x-h264,stream-format=byte-stream,alignment=au !
      appsink name=sink max-buffers=4 drop=false sync=false
  # Gimbal commands only from the operator's host, signed with its certificate (behind the router's
  # access control: a second check on the drone itself).
  command_senders: [operator1]
  # The gimbal through mavlink-router (mavlink-router.conf here), which owns the Pixhawk's serial port.
  gimbal:
    type: mavlink
    endpoint: udp:127.0.0.1:14560
