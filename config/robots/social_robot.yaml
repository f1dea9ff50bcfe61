# Joint map of urdf/social_robot.urdf: which gesture feature drives which joint, and how.
# Format and rules: gesture_node/robot/joint_map.py. Features: gesture_node/robot/retarget.py.
# target = offset + direction * gain * feature; the safety filter then keeps every command
# inside limits (URDF range, or the tighter one given here), max_velocity and max_acceleration.
# The arm offsets are the human rest-pose angles (retarget.REST_ANGLES), so the arms copy the
# person's absolute arm angles. Dynamixel X-series, Protocol 2.0.
robot: urdf/social_robot.urdf
rate_hz: 60

joints:
  torso_lean:
    feature: torso_pitch
    max_velocity: 0.8
    max_acceleration: 4.0
    dynamixel: {id: 1, model: XM540-W270}
  torso_roll:
    feature: torso_roll
    limits: [-0.2, 0.2]
    max_velocity: 0.8
    max_acceleration: 4.0
    dynamixel: {id: 2, model: XM540-W270}

  head_pan:
    feature: head_yaw
    max_acceleration: 20.0
    dynamixel: {id: 3, model: XM430-W210}
  head_tilt:
    feature: head_pitch
    limits: [-0.5, 0.6]
    max_acceleration: 20.0
    dynamixel: {id: 4, model: XM430-W210}
  head_roll:
    feature: head_roll
    limits: [-0.3, 0.3]
    max_velocity: 3.0
    max_acceleration: 15.0
    dynamixel: {id: 5, model: XL430-W250}
  jaw:
    feature: jaw_open
    gain: 0.45
    max_acceleration: 60.0
    dynamixel: {id: 6, model: XL330-M288}
  left_eyelid:
    feature: left_eye_close
    gain: 1.3
    max_acceleration: 100.0
    dynamixel: {id: 7, model: XL330-M077}
  right_eyelid:
    feature: right_eye_close
    gain: 1.3
    max_acceleration: 100.0
    dynamixel: {id: 8, model: XL330-M077}
  left_brow:
    feature: left_brow_raise
    gain: 0.35
    max_acceleration: 40.0
    dynamixel: {id: 9, model: XL330-M077}
  right_brow:
    feature: right_brow_raise
    gain: 0.35
    max_acceleration: 40.0
    dynamixel: {id: 10, model: XL330-M077}

  left_shoulder_pitch:
    feature: left_shoulder_pitch
    max_acceleration: 20.0
    dynamixel: {id: 11, model: XM430-W350}
  left_shoulder_roll:
    feature: left_shoulder_roll
    offset: 0.071
    limits: [-0.1, 1.6]
    max_acceleration: 20.0
    dynamixel: {id: 12, model: XM430-W350}
  left_elbow_yaw:
    feature: left_elbow_yaw
    offset: -0.162
    max_acceleration: 25.0
    dynamixel: {id: 13, model: XM430-W210}
  left_elbow_roll:
    feature: left_elbow_roll
    offset: 0.416
    max_acceleration: 25.0
    dynamixel: {id: 14, model: XM430-W210}
  left_hand:
    feature: left_hand_close
    max_acceleration: 30.0
    dynamixel: {id: 15, model: XL330-M288}

  right_shoulder_pitch:
    feature: right_shoulder_pitch
    max_acceleration: 20.0
    dynamixel: {id: 21, model: XM430-W350}
  right_shoulder_roll:
    feature: right_shoulder_roll
    offset: -0.071
    limits: [-1.6, 0.1]
    max_acceleration: 20.0
    dynamixel: {id: 22, model: XM430-W350}
  right_elbow_yaw:
    feature: right_elbow_yaw
    offset: 0.162
    max_acceleration: 25.0
    dynamixel: {id: 23, model: XM430-W210}
  right_elbow_roll:
    feature: right_elbow_roll
    offset: 0.416
    max_acceleration: 25.0
    dynamixel: {id: 24, model: XM430-W210}
  right_hand:
    feature: right_hand_close
    max_acceleration: 30.0
    dynamixel: {id: 25, model: XL330-M288}
