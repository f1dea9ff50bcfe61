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

"""Where the package's shipped files are: the source tree first, then the installed share."""

import pathlib

PACKAGE = 'gesture_node'
# The folder that holds the gesture_node package: the source tree (models/, config/, urdf/ beside
# it) in a checkout, site-packages in an install. Child processes get it on their PYTHONPATH.
PACKAGE_PARENT = pathlib.Path(__file__).resolve().parents[1]


def installed_share():
    """Return the installed share folder (ament index) as a Path; None when not installed."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return pathlib.Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, OSError, ValueError):
        return None


def package_roots():
    """Folders that may hold models/, config/ and urdf/: the source tree, then the install."""
    share = installed_share()
    return [PACKAGE_PARENT] + ([share] if share is not None else [])


def shipped_dirs(name):
    """Return the candidate folders for ``name`` (``models``, ``config``, ...) in lookup order."""
    return [root / name for root in package_roots()]
