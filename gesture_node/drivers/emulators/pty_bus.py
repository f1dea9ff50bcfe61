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
The serial bus every servo emulator runs on: a pseudo-terminal, its line timing, its cable.

A :class:`PtyBus` opens a pty, keeps its slave end open and points a stable symlink
(``/tmp/gesture_NAME_...``) at it; a driver opens the symlink as it would open /dev/ttyUSB0.
One thread reads the driver's bytes from the master end, cuts them into instruction packets
(the protocol's ``PacketReader``) and writes each reply back at the line speed the driver set
(10 bits per byte, after the bus is free of the bytes before it); another steps the servos'
motion at ``physics_hz``. ``disconnect`` / ``reconnect`` pull and plug the cable. What the
servos answer is the subclass's: ``_answer(packet, now, baud)`` returns the replies as
(delay s, bytes) in order (dynamixel_bus for Protocol 2.0, small_servo_bus for Protocol 1.0
and Feetech).
"""

import collections
import fcntl
import os
import secrets
import select
import struct
import tempfile
import termios
import threading
import time
import tty

from gesture_node.errors import GestureError

TERMIOS_SPEEDS = {getattr(termios, n): int(n[1:]) for n in dir(termios)
                  if n.startswith('B') and n[1:].isdigit()}    # termios.B57600 -> 57600


def _line_baud(fd):
    """Return the line speed the driver set on the pty, in bit/s (0 when unknown)."""
    try:
        buf = bytearray(44)
        fcntl.ioctl(fd, 0x802C542A, buf)  # TCGETS2 (Linux): numeric c_ispeed / c_ospeed
        return struct.unpack_from('I', buf, 40)[0]
    except OSError:
        return TERMIOS_SPEEDS.get(termios.tcgetattr(fd)[5], 0)


class _Pty:
    """A pseudo-terminal pair with the symlink `link` pointing at its slave end."""

    def __init__(self, link):
        if os.path.lexists(link) and not os.path.islink(link):
            raise GestureError(f'refusing to replace {link}: it exists and is not a symlink')
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.wake_r, self.wake_w = os.pipe()
        temporary = f'{link}.{secrets.token_hex(4)}'
        os.symlink(os.ttyname(self.slave), temporary)
        os.replace(temporary, link)
        self.link = link

    def close(self):
        os.write(self.wake_w, b'x')

    def release(self):
        for fd in (self.master, self.slave, self.wake_r, self.wake_w):
            os.close(fd)


class PtyBus:
    """
    Emulated servos on a pty; `port` is the path a driver opens.

    Use as a context manager, or call start() and close(). ``goal_writes`` holds one entry per
    instruction that set Goal Position (at ``goal_address``), as (arrival time on
    time.monotonic(), IDs of the servos that took it). A subclass gives the servos and
    ``_answer(packet, now, baud)``: the replies to one instruction packet as (delay_s, bytes).
    """

    def __init__(self, servos, name, reader, goal_address, link=None, physics_hz=250.0,
                 goal_record=200_000):
        """Put `servos` on a bus called `name` (threads, default port); `reader` cuts packets."""
        self.servos = servos
        self.name = name
        self.port = link or os.path.join(
            tempfile.gettempdir(), f'gesture_{name}_{os.getpid()}_{secrets.token_hex(3)}')
        self.physics_hz = physics_hz
        self.goal_address = goal_address
        self.lock = threading.Lock()
        self.instructions = 0
        self.goal_writes = collections.deque(maxlen=goal_record)  # (monotonic time, IDs)
        self._reader = reader
        self._bus_free_at = 0.0
        self._pty = None
        self._serve_thread = None
        self._running = False
        self._physics_thread = None

    def __enter__(self):
        """Start the bus."""
        self.start()
        return self

    def __exit__(self, *exc):
        """Stop the bus."""
        self.close()

    def start(self):
        """Create the pty, start the bus and physics threads; return the port path."""
        if self._running:
            return self.port
        self._running = True
        self._physics_thread = threading.Thread(target=self._physics, daemon=True,
                                                name=f'{self.name}-physics')
        self._physics_thread.start()
        try:
            self.reconnect()
        except BaseException:
            self.close()
            raise
        return self.port

    def close(self):
        """Stop everything and remove the port symlink."""
        self.disconnect()
        self._running = False
        if self._physics_thread is not None:
            self._physics_thread.join()
            self._physics_thread = None

    def servo(self, servo_id):
        """Return the emulated servo that currently has ID `servo_id`."""
        for servo in self.servos:
            if servo.servo_id == servo_id:
                return servo
        raise KeyError(f'no emulated servo with ID {servo_id}')

    def value(self, servo_id, name):
        """Read control-table item `name` of servo `servo_id` (thread-safe)."""
        with self.lock:
            return self.servo(servo_id).get(name)

    def goal_write_record(self):
        """Return a copy of ``goal_writes``: [(monotonic arrival time, IDs)], oldest first."""
        with self.lock:
            return list(self.goal_writes)

    def _note_goals(self, now, address, length, ids):
        """Record the servos `ids` that took a write of `length` bytes at `address` at `now`."""
        if ids and address <= self.goal_address < address + length:
            self.goal_writes.append((now, tuple(ids)))

    # -- the cable -------------------------------------------------------------------------

    def disconnect(self):
        """Pull the cable: close the pty (the driver's port fails) and remove the symlink."""
        pty, thread = self._pty, self._serve_thread
        self._pty = self._serve_thread = None
        if pty is None:
            return
        pty.close()
        thread.join()
        pty.release()
        try:
            os.unlink(self.port)
        except FileNotFoundError:
            pass

    def reconnect(self):
        """Plug the cable back: a new pty behind the same symlink path."""
        if self._pty is not None:
            return
        self._reader.clear()
        self._pty = _Pty(self.port)
        self._serve_thread = threading.Thread(target=self._serve, args=(self._pty,),
                                              daemon=True, name=f'{self.name}-bus')
        self._serve_thread.start()

    # -- threads ---------------------------------------------------------------------------

    def _physics(self):
        period = 1.0 / self.physics_hz
        last = next_tick = time.monotonic()
        while self._running:
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_tick = time.monotonic()
            now = time.monotonic()
            with self.lock:
                for servo in self.servos:
                    servo.step(now - last, now)
            last = now

    def _serve(self, pty):
        while True:
            ready, _, _ = select.select([pty.master, pty.wake_r], [], [], 0.5)
            if pty.wake_r in ready:
                return
            if not ready:
                continue
            try:
                data = os.read(pty.master, 4096)
            except OSError:
                return
            arrived = time.monotonic()
            baud = _line_baud(pty.slave)
            for packet in self._reader.feed(data):
                self._transmit(pty, packet, arrived, baud)

    def _transmit(self, pty, packet, arrived, baud):
        byte_s = 10.0 / baud if baud else 0.0
        t = max(arrived, self._bus_free_at) + packet.size * byte_s
        with self.lock:
            self.instructions += 1
            replies = self._answer(packet, arrived, baud)
        for delay, data in replies:
            t += delay + len(data) * byte_s
            while time.monotonic() < t:
                time.sleep(max(0.0, t - time.monotonic()))
            view = memoryview(data)
            while view:
                view = view[os.write(pty.master, view):]
        self._bus_free_at = t
