# servo_controller node (gesture_node/ros/nodes/servo_controller.py): hobby servos on a Maestro.
# Without hardware: `gesture emulate maestro` prints a port; `gesture emulate maestro --usb`
# prints a socket path for usb_emulator (with usb: true).
/**/servo_controller:
  ros__parameters:
    port: /dev/ttyACM0              # the Maestro Command Port (or TTL serial)
    usb: false                      # native USB interface (pyusb) instead of the serial port
    serial_number: ''               # USB: which Maestro ('' = the only one)
    usb_emulator: ''                # USB: socket of `gesture emulate maestro --usb`
    baud_rate: 115200               # TTL serial only
    device_number: -1               # Pololu protocol device number (-1 = compact protocol)
    crc: false                      # the Maestro's "Enable CRC" setting
    joint_map: small_servo_robot    # its joints with a maestro binding are driven
    rate_hz: 0.0                    # command rate; 0 = the joint map's rate_hz
    watchdog_s: 0.5                 # no joint_commands for this long: ease to the rest pose
    reconnect_interval_s: 1.0       # how often a lost Maestro is re-opened
    realtime_priority: 50           # SCHED_FIFO command thread where permitted (0: off)
