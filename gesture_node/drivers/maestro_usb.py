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

"""A Pololu Maestro on its native USB interface: vendor control requests through pyusb."""

import errno

import usb.core
import usb.util

from gesture_node.drivers.maestro import Maestro
from gesture_node.drivers.maestro import MICRO_SERVO_OFFSET
from gesture_node.drivers.maestro import PRODUCT_NAMES
from gesture_node.drivers.maestro import PRODUCTS
from gesture_node.drivers.maestro import REQUEST_CLEAR_ERRORS
from gesture_node.drivers.maestro import REQUEST_GET_SERVO_SETTINGS
from gesture_node.drivers.maestro import REQUEST_GET_VARIABLES
from gesture_node.drivers.maestro import REQUEST_SET_SERVO_VARIABLE
from gesture_node.drivers.maestro import REQUEST_SET_TARGET
from gesture_node.drivers.maestro import SERVO_STATUS_BYTES
from gesture_node.drivers.maestro import VENDOR_ID
from gesture_node.drivers.maestro import VENDOR_IN
from gesture_node.drivers.maestro import VENDOR_OUT
from gesture_node.errors import GestureError


class MaestroUsb(Maestro):
    """
    A Maestro on its native USB interface (vendor control requests), via pyusb.

    serial_number picks one of several Maestros; backend is a pyusb backend (None: libusb).
    """

    def __init__(self, channels, serial_number=None, backend=None, timeout_ms=500):
        """Configure (nothing is opened until open())."""
        super().__init__(channels)
        self.serial_number = serial_number
        self.backend = backend
        self.timeout_ms = int(timeout_ms)
        self.servo_count = 0
        self._device = None

    def describe(self):
        """Where this Maestro is, for messages."""
        if self._device is None:
            wanted = f' {self.serial_number}' if self.serial_number else ''
            return f'Maestro{wanted} on USB'
        return f'{PRODUCT_NAMES[self.servo_count]} {self.serial_number} on USB'

    def _open(self):
        try:
            found = list(usb.core.find(find_all=True, idVendor=VENDOR_ID, backend=self.backend,
                                       custom_match=lambda d: d.idProduct in PRODUCTS))
        except usb.core.NoBackendError:
            raise GestureError('cannot look for a Maestro on USB: no libusb backend '
                               '(install libusb-1.0)') from None
        except usb.core.USBError as e:
            raise GestureError(f'cannot list USB devices: {e}') from None
        serials = []
        for device in found:
            try:
                serials.append(device.serial_number)
            except (usb.core.USBError, ValueError):
                serials.append(None)
        matches = [(d, s) for d, s in zip(found, serials)
                   if self.serial_number is None or s == self.serial_number]
        if not matches:
            wanted = f' with serial number {self.serial_number}' if self.serial_number else ''
            seen = f' (found {", ".join(str(s) for s in serials)})' if found else ''
            hint = ('; unreadable serial numbers usually mean missing USB permissions '
                    '(udev rule)' if None in serials else '')
            raise GestureError(f'no Maestro{wanted} found on USB (vendor 0x{VENDOR_ID:04x})'
                               f'{seen}{hint}')
        if len(matches) > 1:
            raise GestureError(f'{len(matches)} Maestros on USB (serial numbers '
                               f'{", ".join(str(s) for _, s in matches)}): choose one with '
                               f'serial_number')
        self._device, self.serial_number = matches[0]
        self.servo_count = PRODUCTS[self._device.idProduct]
        for channel in self.channels.values():
            if channel.channel >= self.servo_count:
                name = PRODUCT_NAMES[self.servo_count]
                self._close()
                raise GestureError(f'Maestro channel {channel.name!r} is {channel.channel}, '
                                   f'but a {name} has channels 0..{self.servo_count - 1}')
        self.connected = True
        try:
            self._error_bits()
        except GestureError:
            self._close()
            self.connected = False
            raise

    def _close(self):
        if self._device is not None:
            usb.util.dispose_resources(self._device)
            self._device = None

    def _control(self, request_type, request, value, index, data_or_length, what):
        try:
            return self._device.ctrl_transfer(request_type, request, value, index,
                                              data_or_length, timeout=self.timeout_ms)
        except usb.core.USBTimeoutError:
            raise self._failed(f'{self.describe()} did not answer {what} within '
                               f'{self.timeout_ms} ms') from None
        except usb.core.USBError as e:
            if e.errno == errno.ENODEV:
                raise self._lost(e) from None
            raise self._failed(f'{self.describe()}: USB request {what} failed: {e}') from None

    def _set_targets(self, targets):
        for channel, target in targets.items():
            self._control(VENDOR_OUT, REQUEST_SET_TARGET, target, channel, None, 'set target')

    def _set_speed(self, channel, units):
        self._control(VENDOR_OUT, REQUEST_SET_SERVO_VARIABLE, units, channel, None,
                      'set speed')

    def _set_acceleration(self, channel, units):
        self._control(VENDOR_OUT, REQUEST_SET_SERVO_VARIABLE, units, channel | 0x80, None,
                      'set acceleration')

    def _read_block(self, request, size, what):
        data = self._control(VENDOR_IN, request, 0, 0, size, what)
        if len(data) != size:
            raise self._failed(f'{self.describe()}: short reply to {what} ({len(data)} of '
                               f'{size} bytes)')
        return bytes(data)

    def _servo_status(self):
        """[(position, target)] of every channel of the device, in quarter-us."""
        size = SERVO_STATUS_BYTES * self.servo_count
        if self.servo_count == 6:
            block = self._read_block(REQUEST_GET_VARIABLES, MICRO_SERVO_OFFSET + size,
                                     'get variables')[MICRO_SERVO_OFFSET:]
        else:
            block = self._read_block(REQUEST_GET_SERVO_SETTINGS, size, 'get servo settings')
        return [(int.from_bytes(block[at:at + 2], 'little'),
                 int.from_bytes(block[at + 2:at + 4], 'little'))
                for at in range(0, size, SERVO_STATUS_BYTES)]

    def _positions(self, channels):
        status = self._servo_status()
        return {ch: status[ch][0] for ch in channels}

    def _moving(self):
        status = self._servo_status()
        return any(target and position != target
                   for position, target in (status[c.channel] for c in self.channels.values()))

    def _error_bits(self):
        size = MICRO_SERVO_OFFSET + SERVO_STATUS_BYTES * 6 if self.servo_count == 6 else 8
        bits = int.from_bytes(self._read_block(REQUEST_GET_VARIABLES, size,
                                               'get variables')[2:4], 'little')
        if bits:
            self._control(VENDOR_OUT, REQUEST_CLEAR_ERRORS, 0, 0, None, 'clear errors')
        return bits
