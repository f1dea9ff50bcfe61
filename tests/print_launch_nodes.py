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
Print the nodes an installed gesture_node launch file would start, without starting them.

    python tests/print_launch_nodes.py sim_playback.launch.py rviz:=true publish_tf:=false

One line per node: package, executable, then its command-line arguments. The real
``launch``/``launch_ros`` evaluate the launch file (its DeclareLaunchArgument defaults, the
given values, then its OpaqueFunction), as ``ros2 launch`` does before it starts anything.
"""

import sys

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LocalSubstitution
from launch.utilities import perform_substitutions


def launched_nodes(launch_file, values):
    """Return (package, executable, arguments) of each Node the launch file makes."""
    share = get_package_share_directory('gesture_node')
    source = PythonLaunchDescriptionSource(f'{share}/launch/{launch_file}')
    context = LaunchContext()
    entities = source.get_launch_description(context).entities
    for entity in entities:
        if isinstance(entity, DeclareLaunchArgument):
            entity.execute(context)
    context.launch_configurations.update(values)
    nodes = []
    for entity in entities:
        if isinstance(entity, OpaqueFunction):
            for node in entity.execute(context):
                # the command: executable (found at start: rviz2 may not be installed),
                # arguments, --ros-args (made at start)
                arguments = [perform_substitutions(context, part) for part in node.cmd[1:]
                             if not any(isinstance(s, LocalSubstitution) for s in part)]
                if '--ros-args' in arguments:
                    arguments = arguments[:arguments.index('--ros-args')]
                nodes.append((node.node_package, node.node_executable, arguments))
    return nodes


def main(argv):
    """Print the nodes of launch file argv[0] with the NAME:=VALUE arguments after it."""
    values = dict(a.split(':=', 1) for a in argv[1:])
    for package, executable, arguments in launched_nodes(argv[0], values):
        print(package, executable, *arguments)


if __name__ == '__main__':
    main(sys.argv[1:])
