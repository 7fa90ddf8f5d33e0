# The usability study's protocol (seed 000 §VII): each participant (here: each simulated operator) does
# 6 tracking runs (3 delays x prediction on/off) and 12 acquisition runs (the same 6 cases, the bullseye
# starting at the picture's bottom left and bottom right), in a balanced random order, not told the delay.
# The paper gives no task geometry; these sizes are ours, each task within ±25° of the rig's axis.
delays_s: [0.5, 1.0, 1.5]
seed: 1
tracking:
  levels: [0.0, -0.22, 0.08, -0.12, 0.2, 0.0]  # m, the line's height over six equal stretches (v down)
  half_length_m: 1.1
  desired_m: 0.04        # the blue band's half width
  adequate_m: 0.08       # the red bounds
  desired_s: 45.0        # the paper's temporal bounds
  adequate_s: 90.0
acquisition:
  radius_m: 0.15
  desired_m: 0.04        # the blue square's half side
  adequate_m: 0.1        # the red square's
  dwell_s: 0.5           # held in the blue square this long to count as acquired (ours: the paper gives none)
  start_offset_m: [0.9, -0.45]
  desired_s: 15.0
  adequate_s: 20.0
calibration:
  # The rater calibration (seed 000 §VII): five example cases, each flown and rated, then its baseline
  # rating shown; three checks rated blind; a participant is proficient when each check is within one unit
  # of its baseline, otherwise three more examples and the checks again. The paper's baselines came from
  # its test pilot; these are the modes of its Fig. 12 for the nearest cases (replace them with your
  # own baseline rater's).
  examples:
    - {task: tracking, delay_s: 0.5, prediction: true, rating: 3}
    - {task: tracking, delay_s: 1.5, prediction: false, rating: 7}
    - {task: acquisition, delay_s: 1.0, prediction: true, start: left, rating: 3}
    - {task: acquisition, delay_s: 1.5, prediction: false, start: right, rating: 5}
    - {task: tracking, delay_s: 1.0, prediction: false, rating: 5}
  checks:
    - {task: tracking, delay_s: 1.0, prediction: true, rating: 3}
    - {task: acquisition, delay_s: 0.5, prediction: false, start: left, rating: 4}
    - {task: tracking, delay_s: 1.5, prediction: false, rating: 7}
  more_examples:
    - {task: acquisition, delay_s: 1.5, prediction: true, start: right, rating: 3}
    - {task: tracking, delay_s: 0.5, prediction: false, rating: 4}
    - {task: acquisition, delay_s: 1.0, prediction: false, start: left, rating: 5}
  within: 1
  rounds: 2
sim:
  distance_m: 3.0        # the task plane ahead of the rig
  camera_hz: 16.0        # the paper's PTZ rate
  display_hz: 20.0
  zoom_mm: 5.0
operators:
  # McRuer & Jex (1967), IEEE Trans. HFE-8(3): the crossover model, ω_c = (π/2 - φ_m)/τ_e, at most omega_max.
  - {name: crossover, kind: crossover, omega_max: 3.0, phase_margin_deg: 40, reaction_s: 0.2, pace_deg_s: 2.5, remnant: 0.1}
  # The paper's high-gain and low-gain operators (seed 000 §IV, after its ref. 16): sharper and faster,
  # or smoother and slower; the values are ours.
  - {name: high-gain, kind: crossover, omega_max: 4.5, phase_margin_deg: 30, reaction_s: 0.15, pace_deg_s: 3.5, remnant: 0.15}
  - {name: low-gain, kind: crossover, omega_max: 1.5, phase_margin_deg: 50, reaction_s: 0.25, pace_deg_s: 1.8, remnant: 0.05}
  # Ferrell (1965), IEEE Trans. HFE-6(1): move, then wait for the picture to show the move and stand still.
  # Each move's size is off by the remnant (one draw per move), which the next move corrects.
  - {name: move-and-wait, kind: move-and-wait, pace_deg_s: 2.5, move_deg: 2.0, still_px: 0.3, remnant: 0.15}
