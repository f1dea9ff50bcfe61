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
Dynamixel Protocol 2.0 packets: CRC-16, byte stuffing, instruction and status packets.

A packet on the wire is::

    FF FF FD 00 | ID | LEN_L LEN_H | INSTRUCTION | PARAMS... | CRC_L CRC_H

LEN counts the instruction, the (stuffed) parameters and the CRC. A status packet is an
instruction packet whose instruction is 0x55 and whose first parameter is the error byte.
Wherever FF FF FD occurs after the length field, the sender inserts an extra FD (byte
stuffing), so a header can never appear inside a packet; the CRC covers the stuffed bytes.

This module is written from the protocol specification, independently of dynamixel_sdk, so that
the emulator built on it checks the SDK rather than mirroring it.
"""

from dataclasses import dataclass

HEADER = b'\xff\xff\xfd\x00'
BROADCAST_ID = 0xFE
MAX_ID = 252

# Instructions.
PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10
STATUS = 0x55
SYNC_READ = 0x82
SYNC_WRITE = 0x83
FAST_SYNC_READ = 0x8A
BULK_READ = 0x92
BULK_WRITE = 0x93
FAST_BULK_READ = 0x9A

# Error byte of a status packet: a number in bits 0-6, the hardware alert in bit 7.
ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07
ERR_ALERT = 0x80

# Longest LEN accepted before the reader treats a header as noise and resynchronises.
MAX_LENGTH = 1024


def _crc_table(poly=0x8005):
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


# CRC-16/BUYPASS (poly 0x8005, MSB first, init 0): the table printed in the Robotis e-manual.
CRC_TABLE = _crc_table()


def crc16(data, crc=0):
    """CRC-16 of `data` as Protocol 2.0 computes it, continuing from `crc`."""
    for byte in data:
        crc = ((crc << 8) ^ CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body):
    """Insert FD after every FF FF FD in `body` (instruction + parameters)."""
    out = bytearray()
    for i, byte in enumerate(body):
        out.append(byte)
        if byte == 0xFD and i >= 2 and body[i - 1] == 0xFF and body[i - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body):
    """Drop the FD that byte stuffing added after each FF FF FD."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if out[-3:] == b'\xff\xff\xfd' and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 2
        else:
            i += 1
    return bytes(out)


def encode(packet_id, instruction, params=b''):
    """Build one packet: header, id, length, stuffed instruction + params, CRC."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([packet_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(packet_id, error, params=b''):
    """Build a status packet (instruction 0x55) with its error byte and parameters."""
    return encode(packet_id, STATUS, bytes([error]) + bytes(params))


def encode_fast_status(segments, data_lengths=None):
    """
    Build the single status packet that answers FAST SYNC READ or FAST BULK READ.

    `segments` is a list of (error, id, data). Each segment is ERROR ID DATA CRC, where CRC is
    the CRC of the packet up to that point, so the last one is the CRC of the whole packet.
    LEN announces one segment per entry of `data_lengths` (default: the segments given); a
    servo that stays silent leaves its segment out, so the packet comes up short, as on a bus.
    dynamixel_sdk 4.1 reads this packet without unstuffing, so it is sent unstuffed.
    """
    if data_lengths is None:
        data_lengths = [len(data) for _, _, data in segments]
    length = 1 + sum(n + 4 for n in data_lengths)
    packet = bytearray(HEADER + bytes([BROADCAST_ID, length & 0xFF, length >> 8, STATUS]))
    for error, servo_id, data in segments:
        packet += bytes([error, servo_id]) + bytes(data)
        crc = crc16(packet)
        packet += bytes([crc & 0xFF, crc >> 8])
    return bytes(packet)


@dataclass
class Packet:
    """
    One decoded packet; `size` is its length on the wire.

    For a status packet, `error` is set and `params` excludes it.
    """

    servo_id: int
    instruction: int
    params: bytes
    crc_ok: bool
    size: int
    error: int = 0


class PacketReader:
    """
    Incremental decoder: feed it bytes as they arrive, collect whole packets.

    Bytes before a header are skipped. A packet with a bad CRC is returned with crc_ok False
    (a servo answers such an instruction with a CRC error).
    """

    def __init__(self):
        """Start with an empty buffer."""
        self.buffer = bytearray()

    def feed(self, data):
        """Append `data` and return the list of packets completed by it."""
        self.buffer += data
        packets = []
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                # Keep a possible partial header at the end.
                del self.buffer[:max(0, len(self.buffer) - 3)]
                return packets
            del self.buffer[:start]
            if len(self.buffer) < 7:
                return packets
            length = self.buffer[5] | (self.buffer[6] << 8)
            if length < 3 or length > MAX_LENGTH:
                del self.buffer[:1]
                continue
            total = 7 + length
            if len(self.buffer) < total:
                return packets
            raw = bytes(self.buffer[:total])
            del self.buffer[:total]
            packets.append(decode(raw))

    def clear(self):
        """Forget any partial packet."""
        self.buffer.clear()


def decode(raw):
    """Decode one complete packet (header included) into a Packet."""
    crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
    body = unstuff(raw[7:-2])
    instruction = body[0] if body else 0
    params = body[1:]
    if instruction == STATUS and params:
        return Packet(raw[4], instruction, bytes(params[1:]), crc_ok, len(raw), params[0])
    return Packet(raw[4], instruction, bytes(params), crc_ok, len(raw))


def u16(data, offset=0):
    """Little-endian unsigned 16-bit value at `offset`."""
    return data[offset] | (data[offset + 1] << 8)


def le_bytes(value, size):
    """`value` as `size` little-endian bytes (two's complement for negatives)."""
    return (value & ((1 << (8 * size)) - 1)).to_bytes(size, 'little')


def le_value(data, signed=False):
    """Little-endian integer from `data`."""
    return int.from_bytes(bytes(data), 'little', signed=signed)
