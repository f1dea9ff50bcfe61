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

"""Sound devices by name or index, as the microphone and audio_player parameters give them."""

from gesture_node.errors import GestureError


def resolve_device(device, kind='input'):
    """Device parameter ('' = default, an index as text, or a name) -> sounddevice device."""
    import sounddevice
    device = str(device).strip()
    if not device:
        return None
    if device.isdigit():
        device = int(device)
    try:
        sounddevice.query_devices(device, kind)
    except ValueError:
        names = ', '.join(repr(d['name']) for d in sounddevice.query_devices()
                          if d[f'max_{kind}_channels'] > 0) or 'none'
        raise GestureError(f'no {kind} device {device!r} (available: {names})') from None
    return device
