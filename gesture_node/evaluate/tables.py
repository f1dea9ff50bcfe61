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


"""Fixed-width text tables for the command line (``gesture evaluate``)."""


def text_table(headers, rows):
    """
    Return the lines of a table: ``headers`` (cell texts) over ``rows`` [(name, cell texts)].

    Names are left-aligned in the first column, cells right-aligned, two spaces apart.
    """
    cells = [list(headers)] + [list(c) for _, c in rows]
    width = max((len(name) for name, _ in rows), default=0) + 2
    col_w = [max(len(r[i]) for r in cells) + 2 for i in range(len(headers))]
    lines = [''.ljust(width) + ''.join(c.rjust(w) for c, w in zip(cells[0], col_w))]
    for name, row in rows:
        lines.append(name.ljust(width) + ''.join(c.rjust(w) for c, w in zip(row, col_w)))
    return lines
