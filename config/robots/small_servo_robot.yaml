# Joint map of urdf/small_servo_robot.urdf: hobby servos on a Pololu Maestro (channels 0-6).
# Format and rules: gesture_node/robot/joint_map.py. Features: gesture_node/robot/retarget.py.
# The right shoulder servo is mounted mirrored (URDF axis -y), so its direction is -1: both arms
# still raise forward together. The small arms exaggerate a little (gain 1.2) and stay in front
# of the body (limits tighter than the servo's +-90 degrees).
robot: urdf/small_servo_robot.urdf
rate_hz: 50

joints:
  head_pan:
    feature: head_yaw
    gain: 1.2
    max_velocity: 4.0
    max_acceleration: 25.0
    maestro: {channel: 0, min_us: 1000, max_us: 2000, neutral_us: 1500}
  head_tilt:
    feature: head_pitch
    gain: 1.2
    limits: [-0.5, 0.5]
    max_velocity: 4.0
    max_acceleration: 25.0
    maestro: {channel: 1, min_us: 1100, max_us: 1900, neutral_us: 1500}
  jaw:
    feature: jaw_open
    gain: 0.5
    max_acceleration: 60.0
    maestro: {channel: 2, min_us: 1200, max_us: 1700, neutral_us: 1200}

  left_shoulder_pitch:
    feature: left_shoulder_pitch
    gain: 1.2
    limits: [-1.57, 0.5]
    max_velocity: 4.0
    max_acceleration: 20.0
    maestro: {channel: 3, min_us: 600, max_us: 2400, neutral_us: 1500}
  left_elbow:
    feature: left_elbow_roll
    offset: 0.416
    max_velocity: 4.0
    max_acceleration: 20.0
    maestro: {channel: 4, min_us: 1000, max_us: 2000, neutral_us: 1000}
  right_shoulder_pitch:
    feature: right_shoulder_pitch
    direction: -1
    gain: 1.2
    limits: [-0.5, 1.57]
    max_velocity: 4.0
    max_acceleration: 20.0
    maestro: {channel: 5, min_us: 2400, max_us: 600, neutral_us: 1500}
  right_elbow:
    feature: right_elbow_roll
    offset: 0.416
    max_velocity: 4.0
    max_acceleration: 20.0
    maestro: {channel: 6, min_us: 1000, max_us: 2000, neutral_us: 1000}
