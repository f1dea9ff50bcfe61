# Copyright 2026 gesture_node contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
An emulated Pololu Maestro: its firmware, its serial Command Port, its native USB interface.

* EmulatedMaestro is the device: per-channel target, speed and acceleration limits, a position
  that moves toward the target every 20 ms servo period in real time, the error register, and
  "on startup or error" home settings (an error sends every channel home; default: off).
  ``target_writes`` records every Set Target / Set Multiple Targets command (serial or USB)
  as (time on its clock, channels), so a benchmark can time a driver's command cycles.
* MaestroPty serves its Command Port on a pseudo-terminal (what /dev/ttyACM0 is for a real one):
  compact and Pololu protocols, optional CRC-7, faults: disconnect() and no_reply.
* MaestroUsbBackend (:mod:`.maestro_usb`) is a pyusb backend: the real
  usb.core.find(idVendor=0x1ffb, backend=...) finds the device and dev.ctrl_transfer() speaks
  its vendor requests; faults: unplug(), no_reply.

Sources: the Pololu Maestro User's Guide (0J40: 4.e errors, 5.c-5.e serial commands) and
Pololu's USB SDK (Maestro/protocol.h, Usc.cs). Not emulated: scripts (only Stop Script and Get
Script Status, answering "stopped"), the Mini SSC command 0xFF, serial timeout, non-servo
channel modes and the TTL port. The USB descriptors describe only the native (vendor) interface.
Run ``python -m gesture_node.drivers.emulators.maestro`` to serve one on a pty until Ctrl-C.
"""

import argparse
import collections
import math
import os
import select
import threading
import time
import tty

from gesture_node.drivers.maestro import crc7


VENDOR_ID = 0x1FFB
PRODUCT_IDS = {6: 0x0089, 12: 0x008A, 18: 0x008B, 24: 0x008C}
SERVO_PERIOD_S = 0.020           # one position update per 20 ms servo period
FIRMWARE_BCD = 0x0104
TARGET_RECORD = 1_000_000        # entries target_writes keeps (48 min of 7 channels at 50 Hz)

# Error register bits (guide 4.e).
SERIAL_SIGNAL, SERIAL_OVERRUN, SERIAL_BUFFER_FULL, SERIAL_CRC, SERIAL_PROTOCOL = range(5)

# Compact command byte -> number of data bytes (None: Set Multiple Targets, counted).
COMMANDS = {0x84: 3, 0x87: 3, 0x89: 3, 0x90: 1, 0x93: 0, 0xA1: 0, 0xA2: 0, 0xA4: 0, 0xAE: 0}
MINI_COMMANDS = {0x8A: 4, 0x9F: None}     # Set PWM, Set Multiple Targets: Mini Maestros only


def _per_channel(value, count, what):
    values = list(value) if isinstance(value, (list, tuple)) else [value] * count
    if len(values) != count:
        raise ValueError(f'{what}: need one value or {count}, got {len(values)}')
    return values


class EmulatedMaestro:
    """
    The Maestro's firmware state; thread-safe, advanced lazily to the current time.

    min_us/max_us are the channel settings the firmware clamps targets to (Maestro defaults
    992..2000 us); home_us is "on startup or error": 0 = off, None = ignore, else go to (us).
    """

    def __init__(self, channels=6, serial_number='00012345', device_number=12, crc=False,
                 min_us=992.0, max_us=2000.0, home_us=0.0, clock=time.monotonic,
                 target_record=TARGET_RECORD):
        """Power up a Micro (6) or Mini (12, 18, 24) Maestro; keep ``target_record`` writes."""
        if channels not in PRODUCT_IDS:
            raise ValueError(f'a Maestro has 6, 12, 18 or 24 channels, not {channels}')
        self.count = channels
        self.product_id = PRODUCT_IDS[channels]
        self.serial_number = serial_number
        self.device_number = device_number
        self.crc = crc
        self.min_target = [round(4 * us) for us in _per_channel(min_us, channels, 'min_us')]
        self.max_target = [round(4 * us) for us in _per_channel(max_us, channels, 'max_us')]
        self.home = [None if us is None else round(4 * us)
                     for us in _per_channel(home_us, channels, 'home_us')]
        self.target = [0] * channels
        self.position = [0.0] * channels       # quarter-us; 0 while the channel is off
        self.velocity = [0.0] * channels       # quarter-us per servo period
        self.speed = [0] * channels
        self.acceleration = [0] * channels
        self.pwm = (0, 0)
        self.errors = 0
        self.target_writes = collections.deque(maxlen=target_record)   # (time, channels)
        self._clock = clock
        self._tick_at = clock()
        self._lock = threading.RLock()
        self._packet = bytearray()
        self._ignoring = False                 # Pololu-protocol packet for another device
        for ch, home in enumerate(self.home):  # startup: jump to home, no limits apply
            if home:
                self.target[ch] = self._clamp(ch, home)
                self.position[ch] = float(self.target[ch])

    # -- the firmware's servo commands (serial and USB share them) --

    def set_target(self, ch, target):
        """Set Target: 0 = off; others clamped to the channel's min/max; off -> on jumps."""
        with self._lock:
            self._advance()
            if target == 0:
                self.target[ch], self.position[ch], self.velocity[ch] = 0, 0.0, 0.0
                return
            self.target[ch] = self._clamp(ch, target)
            unlimited = self.speed[ch] == 0 and self.acceleration[ch] == 0
            if self.position[ch] == 0 or unlimited:   # no idea where an unpowered servo is
                self.position[ch], self.velocity[ch] = float(self.target[ch]), 0.0

    def command_targets(self, first, targets):
        """Set Target / Set Multiple Targets as a command: set them, record it."""
        with self._lock:
            for i, target in enumerate(targets):
                self.set_target(first + i, target)
            self.target_writes.append((self._clock(), tuple(range(first, first + len(targets)))))

    def target_write_record(self):
        """Return a copy of ``target_writes``: [(time, channels)], oldest first."""
        with self._lock:
            return list(self.target_writes)

    def set_speed(self, ch, speed):
        """Set Speed in 0.25 us / 10 ms (0 = unlimited)."""
        with self._lock:
            self._advance()
            self.speed[ch] = speed

    def set_acceleration(self, ch, acceleration):
        """Set Acceleration in 0.25 us / 10 ms / 80 ms, 0..255 (0 = unlimited)."""
        with self._lock:
            self._advance()
            self.acceleration[ch] = min(acceleration, 255)

    def get_position(self, ch):
        """Get Position: the pulse width now sent, quarter-us (0 = off)."""
        with self._lock:
            self._advance()
            return round(self.position[ch])

    def moving(self):
        """Get Moving State: is any limited channel still short of its target."""
        with self._lock:
            self._advance()
            return any(t and round(p) != t for p, t in zip(self.position, self.target))

    def take_errors(self):
        """Get Errors: the error register, cleared by reading it."""
        with self._lock:
            errors, self.errors = self.errors, 0
            return errors

    def go_home(self):
        """Go Home: every channel to its home setting (off, ignore, or go to under limits)."""
        with self._lock:
            self._advance()
            for ch, home in enumerate(self.home):
                if home is not None:
                    self.set_target(ch, home)

    def flag_error(self, bit):
        """Set an error bit; like the firmware, an error sends every channel home."""
        with self._lock:
            self.errors |= 1 << bit
            self.go_home()

    def servo_status(self, ch):
        """(position, target, speed, acceleration) as the USB variables report them."""
        with self._lock:
            self._advance()
            return round(self.position[ch]), self.target[ch], self.speed[ch], \
                self.acceleration[ch]

    # -- the serial command processor --

    def serial_bytes(self, data):
        """Feed bytes from the serial line; return the reply bytes."""
        with self._lock:
            reply = bytearray()
            for byte in data:
                reply += self._serial_byte(byte)
            return bytes(reply)

    def _commands(self):
        return COMMANDS if self.count == 6 else {**COMMANDS, **MINI_COMMANDS}

    def _serial_byte(self, byte):
        if byte & 0x80:                                  # a command byte starts a packet
            if self._packet:                             # ... interrupting an unfinished one
                self.flag_error(SERIAL_PROTOCOL)
            self._packet, self._ignoring = bytearray([byte]), False
            if byte != 0xAA and byte not in self._commands():
                self._packet = bytearray()
                self.flag_error(SERIAL_PROTOCOL)
                return b''
            return self._complete()
        if self._ignoring:
            return b''
        if not self._packet:                             # a data byte with no command
            self.flag_error(SERIAL_PROTOCOL)
            return b''
        self._packet.append(byte)
        if self._packet[0] == 0xAA and len(self._packet) == 2 and byte != self.device_number:
            self._packet, self._ignoring = bytearray(), True
            return b''
        if self._packet[0] == 0xAA and len(self._packet) == 3 \
                and byte | 0x80 not in self._commands():
            self._packet = bytearray()
            self.flag_error(SERIAL_PROTOCOL)
            return b''
        return self._complete()

    def _complete(self):
        packet = self._packet
        body = packet[2:] if packet[0] == 0xAA else packet
        if not body:
            return b''
        command, data = body[0] | 0x80, body[1:]
        size = self._commands()[command]
        if size is None:                                 # count, first channel, 2 per target
            if not data:
                return b''
            size = 2 + 2 * data[0]
        if len(data) < size + self.crc:
            return b''
        self._packet = bytearray()
        if self.crc and crc7(packet[:-1]) != packet[-1]:
            self.flag_error(SERIAL_CRC)                  # the packet is ignored
            return b''
        return self._execute(command, data[:size])

    def _execute(self, command, data):
        if command in (0x84, 0x87, 0x89, 0x90) and data[0] >= self.count:
            self.flag_error(SERIAL_PROTOCOL)
            return b''
        if command == 0x84:
            self.command_targets(data[0], [data[1] | data[2] << 7])
        elif command in (0x87, 0x89):
            value = data[1] | data[2] << 7
            {0x87: self.set_speed, 0x89: self.set_acceleration}[command](data[0], value)
        elif command == 0x90:
            position = self.get_position(data[0])
            return bytes([position & 0xFF, position >> 8 & 0xFF])
        elif command == 0x93:
            return bytes([int(self.moving())])
        elif command == 0xA1:
            errors = self.take_errors()
            return bytes([errors & 0xFF, errors >> 8])
        elif command == 0xA2:
            self.go_home()
        elif command == 0x8A:
            self.pwm = (data[0] | data[1] << 7, data[2] | data[3] << 7)
        elif command == 0x9F:
            count, first = data[0], data[1]
            if count == 0 or first + count > self.count:
                self.flag_error(SERIAL_PROTOCOL)
                return b''
            self.command_targets(first, [data[2 + 2 * i] | data[3 + 2 * i] << 7
                                         for i in range(count)])
        elif command == 0xAE:
            return b'\x01'                               # Get Script Status: stopped
        return b''                                       # 0xA4 Stop Script: none runs

    # -- motion --

    def _clamp(self, ch, target):
        return min(max(target, self.min_target[ch]), self.max_target[ch])

    def _advance(self):
        """Run the servo-period updates due since the last call."""
        now = self._clock()
        while self._tick_at + SERVO_PERIOD_S <= now:
            if not any(t and p != t for p, t in zip(self.position, self.target)):
                self._tick_at += math.floor((now - self._tick_at) / SERVO_PERIOD_S) \
                    * SERVO_PERIOD_S
                break
            self._tick_at += SERVO_PERIOD_S
            for ch in range(self.count):
                self._step(ch)

    def _step(self, ch):
        """
        Move one channel through one 20 ms servo period.

        Speed units (0.25 us / 10 ms) are 2 quarter-us per period; acceleration units
        (0.25 us / 10 ms / 80 ms) are 1/2 quarter-us per period^2. With an acceleration limit
        the channel also slows down in time to stop on its target.
        """
        target, position = self.target[ch], self.position[ch]
        if target == 0 or position == target:
            self.velocity[ch] = 0.0
            return
        distance = target - position
        top = 2.0 * self.speed[ch] if self.speed[ch] else math.inf
        accel = self.acceleration[ch] / 2.0
        if accel:
            brake = math.sqrt(accel * accel / 4 + 2 * accel * abs(distance)) - accel / 2
            wanted = math.copysign(min(top, brake), distance)
            velocity = self.velocity[ch] + min(max(wanted - self.velocity[ch], -accel), accel)
        else:
            velocity = math.copysign(top, distance)
        if velocity * distance > 0 and abs(velocity) >= abs(distance):
            self.position[ch], self.velocity[ch] = float(target), 0.0
        else:
            self.position[ch], self.velocity[ch] = position + velocity, velocity


class MaestroPty:
    """
    The Maestro's Command Port on a pseudo-terminal; ``port`` is the path to open.

    Faults: disconnect() closes the pty master as an unplugged Maestro would vanish (reads and
    writes on the port then fail); no_reply = True drops every reply byte. ``received`` logs
    every byte the port got.
    """

    def __init__(self, maestro=None, **maestro_args):
        """Serve ``maestro`` (or a new EmulatedMaestro(**maestro_args)) until close()."""
        self.maestro = maestro if maestro is not None else EmulatedMaestro(**maestro_args)
        self.no_reply = False
        self.received = bytearray()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._busy = threading.Lock()          # held while a read is being processed
        self._thread = threading.Thread(target=self._serve, name='maestro-pty', daemon=True)
        self._thread.start()

    def _serve(self):
        while not self._stop.is_set():
            if not select.select([self._master], [], [], 0.02)[0]:
                continue
            with self._busy:
                try:
                    data = os.read(self._master, 1024)
                except OSError:
                    return
                self.received += data
                reply = self.maestro.serial_bytes(data)
                if reply and not self.no_reply:
                    os.write(self._master, reply)

    def drain(self, timeout=1.0):
        """Wait until every byte written to the port so far has been processed."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._busy:
                if not select.select([self._master], [], [], 0)[0]:
                    return
            time.sleep(0.001)
        raise TimeoutError(f'emulated Maestro on {self.port} still busy after {timeout} s')

    def disconnect(self):
        """Unplug: stop serving and close both ends of the pty; the port path disappears."""
        if self._master is None:
            return
        self._stop.set()
        self._thread.join()
        os.close(self._master)
        os.close(self._slave)
        self._master = self._slave = None

    close = disconnect

    def __enter__(self):
        """Use as a context manager that disconnects on exit."""
        return self

    def __exit__(self, *exc):
        """Disconnect."""
        self.disconnect()


def _servo_bytes(position, target, speed, acceleration):
    return position.to_bytes(2, 'little') + target.to_bytes(2, 'little') \
        + speed.to_bytes(2, 'little') + bytes([acceleration])


def main(argv=None):
    """Serve an emulated Maestro on a pty and print the port to open."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument('--channels', type=int, default=6, choices=sorted(PRODUCT_IDS))
    parser.add_argument('--crc', action='store_true', help='expect a CRC-7 byte per packet')
    args = parser.parse_args(argv)
    with MaestroPty(channels=args.channels, crc=args.crc) as pty:
        print(pty.port, flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


if __name__ == '__main__':
    main()
