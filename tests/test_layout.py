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

"""The package's layout: no import cycle, and rclpy and launch only inside gesture_node/ros/."""

import ast
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'gesture_node'
ROS_ONLY = ('rclpy', 'launch', 'launch_ros')
COMMANDS = ('gesture_node.cli', 'gesture_node.demo')   # top-level modules above the subpackages


def module_name(path):
    """Return the dotted name of a file of the package (a package's __init__ is the package)."""
    parts = path.relative_to(REPO).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def modules():
    """Return {dotted name: parsed tree} of every module of the package."""
    return {module_name(path): ast.parse(path.read_text(), str(path))
            for path in sorted(PACKAGE.rglob('*.py'))}


def imported_names(name, tree, is_package):
    """Yield every name that ``name`` imports, at module level or inside functions."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split('.') if is_package else name.split('.')[:-1]
                base = base[:len(base) - node.level + 1]
                source = '.'.join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            yield source
            yield from (f'{source}.{alias.name}' for alias in node.names)


def import_graph():
    """Return {module: modules of the package it imports}, less its own enclosing packages."""
    trees = modules()
    packages = {module_name(path) for path in PACKAGE.rglob('__init__.py')}
    graph = {}
    for name, tree in trees.items():
        targets = set()
        for imported in imported_names(name, tree, name in packages):
            if imported in trees and imported != name and not name.startswith(imported + '.'):
                targets.add(imported)
        # `from pkg import module` names the module; the package itself then only counts when
        # something other than a submodule is taken from it.
        graph[name] = {t for t in targets
                       if t not in packages or not any(o.startswith(t + '.') for o in targets)}
    return graph


def cycles(graph):
    """Return the strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
    assert cycles({'a': {'b'}, 'b': set()}) == []


def test_no_module_of_the_package_imports_itself_back():
    """Imports inside functions count too: a lazy import hides a cycle, it does not remove it."""
    graph = import_graph()
    assert len(graph) > 50 and graph['gesture_node.ros.run']
    found = cycles(graph)
    assert not found, 'import cycles: ' + '; '.join(' <-> '.join(c) for c in found)


def part(module):
    """Return the subpackage a module belongs to, or '' for the package's top level."""
    parts = module.split('.')
    return parts[1] if len(parts) > 2 else ''


def test_subpackages_depend_on_each_other_one_way():
    """No cycle between subpackages; the top-level foundation imports none of them."""
    graph = import_graph()
    parts = {}
    for module, imported in graph.items():
        if module in COMMANDS:
            continue
        parts.setdefault(part(module), set()).update(
            part(i) for i in imported if part(i) != part(module))
    assert not parts[''], f'the foundation imports subpackages: {sorted(parts[""])}'
    found = cycles(parts)
    assert not found, 'subpackage cycles: ' + '; '.join(' <-> '.join(c) for c in found)


def test_rclpy_and_launch_are_imported_only_under_gesture_node_ros():
    """The core, the benchmarks and the CLI run without ROS; nodes and launch helpers do not."""
    offenders = []
    for name, tree in modules().items():
        if name == 'gesture_node.ros' or name.startswith('gesture_node.ros.'):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = [alias.name.split('.')[0] for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                roots = [node.module.split('.')[0]]
            else:
                continue
            offenders += [f'{name}:{node.lineno} imports {root}' for root in roots
                          if root in ROS_ONLY]
    assert not offenders, '\n'.join(offenders)
