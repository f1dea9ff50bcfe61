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

"""SCHED_FIFO for a bus thread, where the system permits it, as ros2_control runs its loop."""

import contextlib
import os


@contextlib.contextmanager
def realtime(priority):
    """
    Run the calling thread under SCHED_FIFO `priority` (None: leave it alone).

    Yields None, or the reason why the system refused (no CAP_SYS_NICE, not Linux), and
    restores the previous policy afterwards. Processes started inside inherit the policy.
    """
    if priority is None:
        yield None
        return
    try:
        previous = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError) as exc:
        yield f'realtime priority {priority} refused: {exc}'
        return
    try:
        yield None
    finally:
        os.sched_setscheduler(0, previous[0], previous[1])
