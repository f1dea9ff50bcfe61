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

"""The robot graph benchmark's figures: pure functions of the probe's and emulator's stamps."""

import math

import numpy as np

from gesture_node.bench.measure import percentile


CYCLE_GAP_S = 0.001      # goal writes closer than this belong to one cycle
KEYS = ('configured_rate_hz', 'seconds', 'command_rate_hz', 'joint_states_rate_hz',
        'bus_rate_hz', 'bus_jitter_ms_p99', 'bus_period_ms_p50', 'bus_period_ms_max',
        'goal_writes_per_servo_hz', 'goal_writes_per_servo_hz_min', 'servos_expected',
        'servos_written', 'command_to_write_ms_p50', 'command_to_write_ms_p95',
        'motion_range_rad')
KILL_KEYS = ('killed_servo_id', 'killed_servo_writes', 'kill_gap_ms_max')


# -- the figures (pure functions of timestamp arrays) -----------------------------------------

def rate_hz(times):
    """Return events per second of sorted ``times`` (s): (n - 1) / span; None under 2 events."""
    times = np.asarray(times, np.float64)
    if times.size < 2 or not times[-1] > times[0]:
        return None
    return float((times.size - 1) / (times[-1] - times[0]))


def cycle_starts(times, gap_s):
    """Return the sorted ``times`` that come more than ``gap_s`` after the one before (+ first)."""
    times = np.sort(np.asarray(times, np.float64))
    if times.size == 0:
        return times
    return times[np.concatenate([[True], np.diff(times) > gap_s])]


def jitter_ms(starts, rate):
    """Return |period - 1 / ``rate``| in ms of each period between cycle ``starts`` (s)."""
    return np.abs(np.diff(np.asarray(starts, np.float64)) - 1.0 / rate) * 1e3


def per_servo_rates(times, ids, servo_ids, start, end):
    """
    Return {servo id: goal writes per second} over [start, end].

    ``times`` and ``ids``: one entry per goal write a servo took. A servo with fewer than two
    writes in the window gets 0.0.
    """
    times, ids = np.asarray(times, np.float64), np.asarray(ids)
    keep = (times >= start) & (times <= end)
    times, ids = times[keep], ids[keep]
    return {int(i): rate_hz(np.sort(times[ids == i])) or 0.0 for i in servo_ids}


def command_to_write_ms(stamps, received, writes):
    """
    Return the delays (ms) from each command's stamp to the first write at or after its receipt.

    ``stamps``, ``received``: per command (s, one clock); ``writes``: sorted write times on the
    same clock. Commands received after the last write are left out.
    """
    stamps, received = np.asarray(stamps, np.float64), np.asarray(received, np.float64)
    writes = np.asarray(writes, np.float64)
    index = np.searchsorted(writes, received, side='left')
    keep = index < writes.size
    return (writes[index[keep]] - stamps[keep]) * 1e3


def longest_gap_ms(times, start, end):
    """Return the longest pause (ms) in [start, end] between sorted ``times`` and the ends."""
    times = np.asarray(times, np.float64)
    inside = times[(times >= start) & (times <= end)]
    return float(np.max(np.diff(np.concatenate([[start], inside, [end]])))) * 1e3


def _round(value, digits=3):
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def graph_keys(probe_record, writes, servos, rate, window, killed=None, kill_at=None):
    """
    Return the figures of one graph (keys without the prefix).

    ``probe_record``: (command receipts, command stamps, command positions (n x joints),
    joint_states receipts), wall clock. ``writes``: (times, ids) of the goal writes, one entry
    per servo, on the wall clock. ``window``: (start, end) wall clock. ``killed``: the servo
    cut off at ``kill_at`` (wall clock), left out of the per-servo figures.
    """
    received, stamps, positions, states = probe_record
    start, end = window
    times, ids = (np.asarray(a) for a in writes)
    keep = (received >= start) & (received <= end)
    expected = [i for i in servos if i != killed]
    order = np.argsort(times, kind='stable')
    times, ids = times[order], ids[order]
    mine = np.isin(ids, expected)
    starts = cycle_starts(times[mine], CYCLE_GAP_S)
    in_window = starts[(starts >= start) & (starts <= end)]
    periods = np.diff(in_window) * 1e3
    jitter = jitter_ms(in_window, rate)
    servo_rates = per_servo_rates(times, ids, expected, start, end)
    in_states = states[(states >= start) & (states <= end)]
    delays = command_to_write_ms(stamps[keep], received[keep], starts)
    moved = positions[keep]
    keys = {
        'configured_rate_hz': rate,
        'seconds': _round(end - start, 2),
        'command_rate_hz': _round(rate_hz(received[keep])),
        'joint_states_rate_hz': _round(rate_hz(in_states)),
        'bus_rate_hz': _round(rate_hz(in_window)),
        'bus_jitter_ms_p99': _round(percentile(jitter, 99)),
        'bus_period_ms_p50': _round(percentile(periods, 50)),
        'bus_period_ms_max': _round(float(periods.max()) if periods.size else None),
        'goal_writes_per_servo_hz': _round(float(np.median(list(servo_rates.values())))),
        'goal_writes_per_servo_hz_min': _round(min(servo_rates.values())),
        'servos_expected': len(expected),
        'servos_written': int(np.unique(ids[(times >= start) & (times <= end)
                                            & np.isin(ids, expected)]).size),
        'command_to_write_ms_p50': _round(percentile(delays, 50)),
        'command_to_write_ms_p95': _round(percentile(delays, 95)),
        'motion_range_rad': _round(float(np.max(np.ptp(moved, axis=0)))
                                   if moved.size else None),
    }
    if killed is not None:
        keys['killed_servo_id'] = killed
        keys['killed_servo_writes'] = int(np.count_nonzero(
            (ids == killed) & (times >= start) & (times <= end)))
        keys['kill_gap_ms_max'] = _round(longest_gap_ms(starts, kill_at, end))
    return keys
