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

"""The emulated Maestro's native USB interface: a pyusb backend speaking its vendor requests."""

import array
import errno
import types

import usb.backend
import usb.core

from gesture_node.drivers.emulators.maestro import _servo_bytes
from gesture_node.drivers.emulators.maestro import FIRMWARE_BCD
from gesture_node.drivers.emulators.maestro import VENDOR_ID


def _usb_error(code, message, err):
    error = usb.core.USBTimeoutError if code == -7 else usb.core.USBError
    return error(message, code, err)


class MaestroUsbBackend(usb.backend.IBackend):
    """
    A pyusb backend whose bus holds the given EmulatedMaestros.

    Faults: unplug(maestro=None) removes one (or all): open handles then fail with
    LIBUSB_ERROR_NO_DEVICE as libusb would; no_reply = True makes every transfer time out.
    """

    def __init__(self, *maestros):
        """Plug these Maestros into the emulated bus."""
        super().__init__()
        self.maestros = list(maestros)
        self.no_reply = False

    def unplug(self, maestro=None):
        """Pull one Maestro (default: all) off the bus."""
        self.maestros = [] if maestro is None else [m for m in self.maestros if m is not maestro]

    def _check(self, maestro):
        if maestro not in self.maestros:
            raise _usb_error(-4, 'No such device (it may have been disconnected)', errno.ENODEV)
        if self.no_reply:
            raise _usb_error(-7, 'Operation timed out', errno.ETIMEDOUT)

    def enumerate_devices(self):
        """Return the Maestros now on the bus."""
        return list(self.maestros)

    def get_parent(self, dev):
        """Return None: no hub is emulated."""
        return None

    def get_device_descriptor(self, dev):
        """Return the device descriptor fields pyusb reads."""
        index = self.maestros.index(dev) if dev in self.maestros else 0
        return types.SimpleNamespace(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0xEF,
            bDeviceSubClass=0x02, bDeviceProtocol=0x01, bMaxPacketSize0=8,
            idVendor=VENDOR_ID, idProduct=dev.product_id, bcdDevice=FIRMWARE_BCD,
            iManufacturer=1, iProduct=2, iSerialNumber=3, bNumConfigurations=1,
            address=2 + index, bus=1, port_number=1 + index, port_numbers=(1 + index,),
            speed=2)

    def get_configuration_descriptor(self, dev, config):
        """Return the one configuration (the native vendor interface)."""
        if config != 0:
            raise IndexError('the emulated Maestro has one configuration')
        return types.SimpleNamespace(
            bLength=9, bDescriptorType=2, wTotalLength=18, bNumInterfaces=1,
            bConfigurationValue=1, iConfiguration=0, bmAttributes=0x80, bMaxPower=50,
            extra_descriptors=[])

    def get_interface_descriptor(self, dev, intf, alt, config):
        """Return interface 0: vendor specific, control transfers only (no endpoints)."""
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError('the emulated Maestro describes interface 0, setting 0 only')
        return types.SimpleNamespace(
            bLength=9, bDescriptorType=4, bInterfaceNumber=0, bAlternateSetting=0,
            bNumEndpoints=0, bInterfaceClass=0xFF, bInterfaceSubClass=0,
            bInterfaceProtocol=0, iInterface=0, extra_descriptors=[])

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        """Refuse: the vendor interface has no endpoints."""
        raise IndexError('the emulated Maestro interface has no endpoints')

    def open_device(self, dev):
        """Return a handle on a plugged-in Maestro."""
        self._check(dev)
        return types.SimpleNamespace(maestro=dev, configuration=1)

    def close_device(self, dev_handle):
        """Nothing to release."""

    def set_configuration(self, dev_handle, config_value):
        """Record the configuration."""
        self._check(dev_handle.maestro)
        dev_handle.configuration = config_value

    def get_configuration(self, dev_handle):
        """Return the configuration in use."""
        return dev_handle.configuration

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        """Only alternate setting 0 exists."""
        self._check(dev_handle.maestro)

    def claim_interface(self, dev_handle, intf):
        """Claiming always succeeds while plugged in."""
        self._check(dev_handle.maestro)

    def release_interface(self, dev_handle, intf):
        """Nothing to release."""

    def is_kernel_driver_active(self, dev_handle, intf):
        """Return False: no kernel driver binds the vendor interface."""
        return False

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data,
                      timeout):
        """Answer GET_DESCRIPTOR, SET_CONFIGURATION and the Maestro's vendor requests."""
        maestro = dev_handle.maestro
        self._check(maestro)
        if bmRequestType == 0x80 and bRequest == 6:
            reply = self._descriptor(maestro, wValue >> 8, wValue & 0xFF)
        elif bmRequestType == 0x00 and bRequest == 9:
            dev_handle.configuration = wValue
            return 0
        elif bmRequestType == 0x40:
            self._vendor_out(maestro, bRequest, wValue, wIndex)
            return len(data)
        elif bmRequestType == 0xC0:
            reply = self._vendor_in(maestro, bRequest)
        else:
            reply = None
        if reply is None:
            raise _usb_error(-9, 'Pipe error', errno.EPIPE)   # the device stalls
        size = min(len(data) * data.itemsize, len(reply))
        data[:size] = array.array('B', reply[:size])
        return size

    def _descriptor(self, maestro, kind, index):
        if kind == 1:
            d = self.get_device_descriptor(maestro)
            return bytes([18, 1, 0x00, 0x02, d.bDeviceClass, d.bDeviceSubClass,
                          d.bDeviceProtocol, d.bMaxPacketSize0]) \
                + VENDOR_ID.to_bytes(2, 'little') + maestro.product_id.to_bytes(2, 'little') \
                + FIRMWARE_BCD.to_bytes(2, 'little') + bytes([1, 2, 3, 1])
        if kind == 2:
            return bytes([9, 2, 18, 0, 1, 1, 0, 0x80, 50, 9, 4, 0, 0, 0, 0xFF, 0, 0, 0])
        if kind != 3:
            return None
        kind_name = 'Micro' if maestro.count == 6 else 'Mini'
        strings = {1: 'Pololu Corporation', 3: maestro.serial_number,
                   2: f'Pololu {kind_name} Maestro {maestro.count}-Channel USB Servo Controller'}
        if index == 0:
            return bytes([4, 3, 0x09, 0x04])                   # LANGID: en-US
        if index not in strings:
            return None
        text = strings[index].encode('utf-16-le')
        return bytes([2 + len(text), 3]) + text

    def _vendor_out(self, maestro, request, value, index):
        channel = index & 0x7F
        if request == 0x86:                                    # REQUEST_CLEAR_ERRORS
            maestro.take_errors()
        elif request not in (0x84, 0x85) or channel >= maestro.count:
            raise _usb_error(-9, 'Pipe error', errno.EPIPE)
        elif request == 0x85:                                  # REQUEST_SET_TARGET
            maestro.command_targets(channel, [value])
        elif index & 0x80:                                     # REQUEST_SET_SERVO_VARIABLE
            maestro.set_acceleration(channel, value)
        else:
            maestro.set_speed(channel, value)

    def _vendor_in(self, maestro, request):
        servos = b''.join(_servo_bytes(*maestro.servo_status(ch)) for ch in range(maestro.count))
        errors = maestro.errors.to_bytes(2, 'little')
        if request == 0x83 and maestro.count == 6:             # REQUEST_GET_VARIABLES, Micro:
            # stack pointers, errors, program counter, stack buffers, scriptDone=1, servos
            return bytes(2) + errors + bytes(92) + b'\x01\x00' + servos
        if request == 0x83:                                    # Mini: the 8-byte header only
            return bytes(2) + errors + bytes(2) + b'\x01\x00'
        if request == 0x87 and maestro.count != 6:             # REQUEST_GET_SERVO_SETTINGS
            return servos
        return None
