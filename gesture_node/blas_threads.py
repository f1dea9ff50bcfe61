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
One BLAS/OpenMP thread for the node processes, chosen before numpy loads.

The nodes do many small matrix products (MFCC, resampling, retargeting), and a multi-threaded
OpenBLAS keeps a worker spinning after each of them (the CPU figures are in the README).
OpenBLAS, MKL and OpenMP read their thread count
once, when the library loads, so the variables are set before the first ``import numpy``:
``gesture_node/ros/nodes/__init__.py`` calls :func:`limit_blas_threads` before anything else, and
every node executable (``ros2 run gesture_node NAME``, the console scripts) passes through it
before its own imports.

``os.environ.setdefault``: a value the user set is kept. Once numpy is loaded the variables
would no longer reach this process and would only leak into its children, so nothing is set.
"""

import os
import sys

VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def limit_blas_threads(threads=1, environ=None):
    """
    Set the BLAS/OpenMP thread variables to ``threads`` unless set; return if it took effect.

    False (nothing set) when numpy is already imported in this process, since its BLAS has
    read its thread count by then. ``environ`` (default os.environ) is for tests.
    """
    if 'numpy' in sys.modules:
        return False
    environ = os.environ if environ is None else environ
    for name in VARIABLES:
        environ.setdefault(name, str(int(threads)))
    return True
