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
Where the shared real material is: ``GESTURE_SHARED_DATA``, else a ``shared/data`` folder.

From a clone, ``../shared/data``; from a colcon workspace (``ws/src/gesture_node``) also
``ws/src/shared``, ``ws/shared`` or a ``shared`` beside ``ws``, the first that exists.
"""

import os
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
SEARCHED = [folder / 'shared' / 'data' for folder in REPO.parents[:3]]


def shared_data_folder():
    """Return the shared data folder (it may not exist: the tests that need it skip)."""
    if os.environ.get('GESTURE_SHARED_DATA'):
        return pathlib.Path(os.environ['GESTURE_SHARED_DATA'])
    return next((folder for folder in SEARCHED if folder.is_dir()), SEARCHED[0])


SHARED_DATA = shared_data_folder()
