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
Publish a speech file as audio_common's audio_capture does: audio, audio_stamped, audio_info.

    python tests/publish_audio.py SPEECH.wav --coding wave --rate 44100
    python tests/publish_audio.py SPEECH.wav --coding mp3 --rate 16000

The file is resampled to ``--rate``, quantised to S16LE (``wave``) or encoded by ffmpeg's
libmp3lame (``mp3``, as audio_capture's lamemp3enc) and published in ``--chunk-ms`` chunks at
real time, each on ``audio`` (AudioData) and ``audio_stamped`` (AudioDataStamped, stamped with
the capture time of its first sample), with AudioInfo on ``audio_info`` (depth 1) at the start
and every second. It starts once something subscribes to audio_info and audio (or
audio_stamped), prints ``first stamp T`` (seconds) and ``sent N chunks``, and ends when every
chunk is acknowledged.
"""

import argparse
import subprocess
import sys
import time

from audio_common_msgs.msg import AudioData, AudioDataStamped, AudioInfo
import numpy as np
import rclpy
from rclpy.duration import Duration
import soundfile

from gesture_node.audio.io import resample

INFO_PERIOD_S = 1.0
MP3_BITRATE = 64        # kbit/s
PUBLISHER_DEPTH = 10    # as audio_capture


def encoded(path, coding, rate, channels):
    """Return (bytes, bytes per second of audio) of the speech file in the coding."""
    x, file_rate = soundfile.read(str(path), dtype='float32', always_2d=True)
    mono = resample(x.mean(axis=1), file_rate, rate)
    pcm = np.repeat((np.clip(mono, -1.0, 1.0) * 32767.0).astype('<i2')[:, None], channels, 1)
    if coding == 'wave':
        return pcm.tobytes(), 2 * channels * rate
    out = subprocess.run(
        ['ffmpeg', '-hide_banner', '-loglevel', 'error', '-f', 's16le', '-ar', str(rate),
         '-ac', str(channels), '-i', 'pipe:0', '-codec:a', 'libmp3lame', '-b:a',
         f'{MP3_BITRATE}k', '-f', 'mp3', 'pipe:1'], input=pcm.tobytes(), capture_output=True,
        check=True, timeout=60)
    return out.stdout, MP3_BITRATE * 1000 // 8


def main(argv=None):
    """Publish the file; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('path')
    parser.add_argument('--coding', default='wave', choices=['wave', 'mp3', 'flac'])
    parser.add_argument('--rate', type=int, default=16000)
    parser.add_argument('--channels', type=int, default=1)
    parser.add_argument('--chunk-ms', type=float, default=20.0)
    parser.add_argument('--timeout', type=float, default=120.0)
    args = parser.parse_args(argv)
    data, per_second = encoded(args.path, 'mp3' if args.coding == 'mp3' else 'wave', args.rate,
                               args.channels)
    rclpy.init()
    node = rclpy.create_node('publish_audio')
    # audio_capture's depth is 10: a subscriber busy for 10 chunks would lose audio there
    audio = node.create_publisher(AudioData, 'audio', PUBLISHER_DEPTH)
    stamped = node.create_publisher(AudioDataStamped, 'audio_stamped', PUBLISHER_DEPTH)
    info_publisher = node.create_publisher(AudioInfo, 'audio_info', 1)
    info = AudioInfo(channels=args.channels, sample_rate=args.rate, sample_format='S16LE',
                     bitrate=MP3_BITRATE, coding_format=args.coding)
    deadline = time.monotonic() + args.timeout
    while not (info_publisher.get_subscription_count()
               and audio.get_subscription_count() + stamped.get_subscription_count()):
        if time.monotonic() > deadline:
            print('no subscriber', file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)                   # the subscriber's side of the match, too
    chunk = max(1, int(per_second * args.chunk_ms / 1000.0))
    if args.coding == 'wave':
        chunk -= chunk % (2 * args.channels)
    start = node.get_clock().now().nanoseconds * 1e-9
    print(f'first stamp {start:.9f}', flush=True)
    info_publisher.publish(info)
    last_info = time.monotonic()
    sent = 0
    for offset in range(0, len(data), chunk):
        due = start + offset / per_second
        stamp = node.get_clock().now()
        msg = AudioData(data=data[offset:offset + chunk])
        stamped_msg = AudioDataStamped(audio=msg)
        seconds = int(due)
        stamped_msg.header.stamp.sec = seconds
        stamped_msg.header.stamp.nanosec = int(round((due - seconds) * 1e9))
        audio.publish(msg)
        stamped.publish(stamped_msg)
        sent += 1
        if time.monotonic() - last_info > INFO_PERIOD_S:
            info_publisher.publish(info)
            last_info = time.monotonic()
        wait = due + chunk / per_second - stamp.nanoseconds * 1e-9
        if wait > 0:
            time.sleep(wait)
    for publisher in (audio, stamped, info_publisher):
        publisher.wait_for_all_acked(Duration(seconds=30))
    print(f'sent {sent} chunks', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
