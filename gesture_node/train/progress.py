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

"""A training run's log (log.csv, TensorBoard when installed) and its stop on SIGINT / SIGTERM."""

import csv
import os
import signal
import sys
import threading


LOG_COLUMNS = ('iteration', 'wall_time', 'split', 'total', 'face', 'body', 'hands',
               'adversarial', 'discriminator', 'speed', 'motion', 'head_speed', 'head_spread')
SHORT_NAMES = {'adversarial': 'adv', 'discriminator': 'D'}    # progress bar labels


# -- logging ----------------------------------------------------------------------------------

class RunLog:
    """log.csv (always) and TensorBoard events (when the tensorboard package is installed)."""

    def __init__(self, run_dir, start_iteration):
        self.path = os.path.join(run_dir, 'log.csv')
        rows = []
        if os.path.isfile(self.path):        # resume: drop rows after the checkpoint
            with open(self.path, newline='', encoding='utf-8') as f:
                rows = [r for r in csv.DictReader(f) if int(r['iteration']) <= start_iteration]
        with open(self.path, 'w', newline='', encoding='utf-8') as f:
            writer = csv.DictWriter(f, LOG_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        self.file = open(self.path, 'a', newline='', encoding='utf-8')
        self.csv = csv.DictWriter(self.file, LOG_COLUMNS)
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self.tensorboard = None
            print(f'tensorboard is not installed: logging to {self.path} only', file=sys.stderr)
        else:
            self.tensorboard = SummaryWriter(os.path.join(run_dir, 'tensorboard'),
                                             purge_step=start_iteration + 1)

    def write(self, iteration, wall_time, split, losses):
        """Append one row (missing losses empty) and the matching TensorBoard scalars."""
        row = {'iteration': iteration, 'wall_time': f'{wall_time:.3f}', 'split': split}
        row.update({k: f'{v:.6g}' for k, v in losses.items()})
        self.csv.writerow(row)
        self.file.flush()
        if self.tensorboard is not None:
            for key, value in losses.items():
                self.tensorboard.add_scalar(f'{split}/{key}', value, iteration)

    def close(self):
        """Close the files."""
        self.file.close()
        if self.tensorboard is not None:
            self.tensorboard.close()


class StopOnSignal:
    """Context manager: SIGINT / SIGTERM only set ``signal``; a second signal aborts at once."""

    def __init__(self):
        self.signal = None
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        return False
