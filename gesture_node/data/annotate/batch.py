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
``gesture annotate VIDEO... -o DIR``: videos of a person talking -> a folder of training clips.

The output folder holds, per video NAME (the file's stem):

* ``NAME/clip_000.npz``, ... the clips (:func:`gesture_node.data.clips.save_clip`: 15 Hz motion,
  the
  speech as loudness-normalised 16 kHz audio, confidence masks, ``meta``);
* ``NAME/annotation.json``, the video's record: source, options, kept and dropped minutes,
  tracking coverage, tracked bone lengths, jaw-loudness correlation, audio-video sync
  (:mod:`.av_sync`), clip list;

plus ``dataset.json`` (how the folder was made, every video's record) and ``annotate.log``
(MediaPipe's own messages from the worker processes).

Each video is checked with ffprobe first (readable, a moving picture, an audio stream), then
tracked in worker processes (:mod:`.extract`; ``--jobs`` of them, and when there are fewer
videos than jobs each video is split into segments tracked side by side), post-processed
(:mod:`.postprocess`) and written to ``.NAME.partial/``, which then replaces ``NAME/`` in one
rename. A video that fails gets one line saying why and the batch goes on; the summary lists
it. Running again skips every video whose ``annotation.json`` matches the source file (size and
modification time) and the options and whose clips are all there, so an interrupted batch
resumes where it stopped; ``--force`` redoes them.

Time: a frame's time is its own presentation timestamp, moved by the difference of the video
and audio streams' start times, so 0 s is the first sample of the extracted audio (nonzero
start times, edit lists, MPEG-TS clocks and variable frame rates included). A video whose
sound is out of step with its picture in the file itself is flagged in the summary
(:mod:`.av_sync`); ``--av-offset SECONDS`` moves the picture that much later against the sound
(the sound is SECONDS late in the file; negative: early).
"""

from concurrent.futures import as_completed
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from dataclasses import dataclass
import hashlib
import json
import math
import multiprocessing
import os
import shutil
import sys
import threading
import time

import numpy as np
from tqdm import tqdm

from gesture_node import frames
from gesture_node.audio import analysis
from gesture_node.audio import features
from gesture_node.audio import io
from gesture_node.data import clips
from gesture_node.data.annotate import av_sync
from gesture_node.data.annotate import extract
from gesture_node.data.annotate import postprocess
from gesture_node.errors import GestureError

RECORD = 'annotation.json'
RECORD_FORMAT = 2         # 2: av_sync and av_offset
LOG = 'annotate.log'
MIN_SEGMENT_FRAMES = 150   # a video is split for parallel tracking into segments this long
MAX_AV_OFFSET_S = 10.0
TRACKER = 'MediaPipe 0.10.21 holistic (pose world landmarks, hands, face mesh)'


@dataclass(frozen=True)
class Options:
    """How videos are annotated; a video is redone when these change."""

    face_model: str = None          # face landmarker .task (blendshapes); None: mesh geometry
    canonical_lengths: bool = True  # bones set to the canonical skeleton's lengths
    max_width: int = extract.MAX_WIDTH
    min_clip_s: float = postprocess.MIN_CLIP_S
    subject: str = None             # None: the video's name
    licence: str = 'unknown (not given to gesture annotate)'
    av_offset: float = 0.0          # s the sound is late in the file (picture moved later)

    def key(self):
        """Return the options as recorded (the face model by file name)."""
        d = asdict(self)
        d['face_model'] = os.path.basename(self.face_model) if self.face_model else None
        d['format'] = RECORD_FORMAT
        return d


def video_names(paths):
    """Output names of ``paths``: the file stems, made unique with a hash of the full path."""
    stems = [os.path.splitext(os.path.basename(os.fspath(p)))[0] for p in paths]
    names = []
    for path, stem in zip(paths, stems):
        if stems.count(stem) > 1:
            digest = hashlib.sha1(os.path.abspath(os.fspath(path)).encode()).hexdigest()[:6]
            stem = f'{stem}-{digest}'
        names.append(stem)
    return names


def _source_stamp(path):
    st = os.stat(path)
    return {'size': st.st_size, 'mtime': round(st.st_mtime, 3)}


def _read_record(folder):
    try:
        with open(os.path.join(folder, RECORD)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def is_complete(out_dir, name, path, options):
    """Tell whether ``out_dir/name`` holds a finished annotation of ``path`` with ``options``."""
    folder = os.path.join(out_dir, name)
    record = _read_record(folder)
    if not record or record.get('status') != 'ok':
        return False
    try:
        stamp = _source_stamp(path)
    except OSError:
        return False
    return (record.get('source') == stamp and record.get('options') == options.key()
            and all(os.path.isfile(os.path.join(folder, c['file'])) for c in record['clips']))


def _write_json(path, data):
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(data, f, indent=2)
        f.write('\n')
    os.replace(tmp, path)


# ---------------------------------------------------------------- worker processes

_PROGRESS = None


def _init_worker(progress_queue, log_path):
    """Worker set-up: the progress queue; stderr (MediaPipe's C++ logging) to the log file."""
    global _PROGRESS
    _PROGRESS = progress_queue
    os.environ.setdefault('GLOG_minloglevel', '1')
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    os.close(fd)


def _track_segment(job):
    """Track one segment in a worker; return (tracks, seconds it took)."""
    info, start, stop, face_model, max_width = job
    started = time.perf_counter()
    tracks = extract.extract_tracks(info, start, stop, face_model, max_width,
                                    progress=_PROGRESS.put if _PROGRESS else None)
    return tracks, time.perf_counter() - started


def _drain(progress_queue, bar):
    while True:
        n = progress_queue.get()
        if n is None:
            return
        bar.update(n)


# ---------------------------------------------------------------- one video's clips

def _no_clip_reason(path, f, n_frames, fps, min_clip_s):
    if not f.anchored.any() and not (f.face_conf > 0).any():
        return f'{path}: no person found in any of its {n_frames} frames'
    usable = f.anchored | (f.face_conf > 0)
    return (f'{path}: a person is tracked in only {usable.sum() / fps:.1f} s, never for '
            f'{min_clip_s:g} s at a stretch (the shortest clip kept)')


def finish_video(path, name, tracks, out_dir, options, seconds=None):
    """
    Post-process one video's tracks, write its clips and record; return (record, parts).

    ``seconds``: the time its tracking took (worker seconds, all segments together).
    """
    f = postprocess.track_frames(tracks)
    speech, rate = io.load_audio(path, target_rate=features.SAMPLE_RATE)
    jaw = np.where(f.face_conf > 0, f.face[:, frames.FACE['jawOpen']], np.nan)
    sync = av_sync.estimate(f.times, jaw, speech, rate)      # the file as it is
    if options.av_offset:
        tracks.times = tracks.times + options.av_offset     # the preview follows too
        f.times = f.times + options.av_offset
    parts = postprocess.make_parts(f, tracks.fps, audio_duration=len(speech) / rate,
                                   canonical_lengths=options.canonical_lengths,
                                   min_clip_s=options.min_clip_s)
    if not parts:
        raise GestureError(_no_clip_reason(path, f, len(tracks), tracks.fps, options.min_clip_s))
    face_source = (f'face landmarker {os.path.basename(options.face_model)} (52 blendshapes, '
                   'head pose matrix)' if options.face_model else
                   'face-mesh geometry (approximation: jawOpen, eyeBlink, brows; others 0)')
    checked = tracks.faces_seen[tracks.faces_seen >= 0]
    meta = {
        'subject': options.subject or name,
        'licence': options.licence,
        'corpus': 'video',
        'importer': 'gesture annotate',
        'tracker': TRACKER,
        'face': face_source,
        'skeleton': ('canonical bone lengths' if options.canonical_lengths
                     else 'tracked bone lengths'),
        'video': os.path.abspath(path),
    }
    partial = os.path.join(out_dir, f'.{name}.partial')
    shutil.rmtree(partial, ignore_errors=True)
    written, jaw, loud = [], [], []
    for k, part in enumerate(parts):
        t = len(part.sequence)
        first = int(round(part.start * rate))
        samples = speech[first:first + int(features.frame_centres(t + 1)[-1])]
        end = part.start + t / frames.FPS
        clip = clips.Clip(part.sequence, samples, rate, part.confidence, dict(
            meta, source=f'{os.path.basename(path)} {part.start:.2f}-{end:.2f} s',
            start_s=round(part.start, 4), segment=k))
        file = f'clip_{k:03d}.npz'
        clips.save_clip(os.path.join(partial, file), clip)
        written.append({'file': file, 'start_s': round(part.start, 3), 'frames': t,
                        'seconds': round(t / frames.FPS, 3)})
        face_ok = part.confidence['confidence_face'] > 0
        jaw.append(part.sequence.face[face_ok, frames.FACE['jawOpen']])
        loud.append(analysis.loudness_db(samples, t)[face_ok])
    kept = sum(c['seconds'] for c in written) / 60.0
    minutes = len(tracks) / tracks.fps / 60.0
    multi = float(np.mean(checked > 1)) if checked.size else 0.0
    notes = [f'more than one face in {multi:.0%} of the checked frames: MediaPipe followed '
             'the most prominent person' if multi > 0.05 else '',
             f'picture moved {options.av_offset:+.2f} s against the sound (--av-offset)'
             if options.av_offset else sync.note()]
    record = {
        'status': 'ok', 'video': os.path.abspath(path), 'name': name,
        'source': _source_stamp(path), 'options': options.key(),
        'frames': len(tracks), 'fps': round(tracks.fps, 3), 'minutes': round(minutes, 4),
        'kept_minutes': round(kept, 4), 'dropped_minutes': round(max(0.0, minutes - kept), 4),
        'tracked': {
            'body': float(f.anchored.mean()),
            'left_hand': float((f.hands_conf[:, 0] > 0).mean()),
            'right_hand': float((f.hands_conf[:, 1] > 0).mean()),
            'face': float((f.face_conf > 0).mean()),
        },
        'faces': {'max': int(checked.max()) if checked.size else 0, 'more_than_one': multi},
        'bone_lengths_tracked': postprocess.tracked_bone_lengths(f),
        'jaw_loudness_r': analysis.pearson(np.concatenate(jaw), np.concatenate(loud))
        if sum(map(len, jaw)) >= 3 else None,
        'av_sync': dict(sync.record(), applied_offset_s=options.av_offset),
        'face_source': face_source,
        'tracking_seconds': round(seconds, 2) if seconds else None,
        'tracking_frames_per_second': (round(len(tracks) / seconds, 2) if seconds else None),
        'clips': written,
        'note': '; '.join(n for n in notes if n),
    }
    _write_json(os.path.join(partial, RECORD), record)
    final = os.path.join(out_dir, name)
    if os.path.exists(final):
        old = os.path.join(out_dir, f'.{name}.old')
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
        os.replace(partial, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(partial, final)
    return record, parts


def _failed(path, name, error):
    return {'status': 'failed', 'video': os.path.abspath(os.fspath(path)), 'name': name,
            'reason': str(error)}


# ---------------------------------------------------------------- the batch

def annotate(videos, out_dir, options=Options(), jobs=1, force=(), progress=True,
             report=None, previews=None):
    """
    Annotate ``videos`` into ``out_dir``; return ({name: record} in input order, statistics).

    ``force``: names to redo even when complete (True: all). ``report(line)`` gets one line per
    failed video as it fails. ``previews``: {name: OUT.mp4} of videos to preview (these are
    always redone: the preview needs their tracks). Each record has ``status`` 'ok', 'skipped'
    (complete from an earlier run) or 'failed' (with ``reason``). The statistics give the
    frames tracked, the wall time (previews not counted) and their ratio, the throughput.
    """
    report = report or (lambda line: None)
    previews = previews or {}
    if jobs < 1:
        raise GestureError(f'--jobs must be at least 1, got {jobs}')
    if options.face_model is not None and not os.path.isfile(options.face_model):
        raise GestureError(f'{options.face_model}: no such face landmarker model')
    os.makedirs(out_dir, exist_ok=True)
    names = video_names(videos)
    records, todo = {}, []
    for path, name in zip(videos, names):
        path = os.fspath(path)
        try:
            info = extract.probe_video(path)
        except GestureError as e:
            records[name] = _failed(path, name, e)
            report(str(e))
            continue
        redo = force is True or name in force or name in previews
        if not redo and is_complete(out_dir, name, path, options):
            records[name] = dict(_read_record(os.path.join(out_dir, name)), status='skipped')
            continue
        todo.append((path, name, info))
    stats = {'frames': 0, 'seconds': 0.0, 'frames_per_second': None}
    if todo:
        extract.import_mediapipe()      # a missing extra is one error, not one per video
        started = time.perf_counter()
        stats['frames'], preview_seconds = _track_all(todo, out_dir, options, jobs, progress,
                                                      records, report, previews)
        stats['seconds'] = time.perf_counter() - started - preview_seconds
        stats['frames_per_second'] = stats['frames'] / max(stats['seconds'], 1e-9)
    ordered = {name: records[name] for name in names if name in records}
    _write_dataset_json(out_dir, options)
    return ordered, stats


def _segment_tracks(future, path):
    """Return (tracks, seconds) of a finished segment; GestureError saying why it failed."""
    try:
        return future.result()
    except BrokenProcessPool:
        raise GestureError(f'{path}: a tracking worker process died (see {LOG})') from None
    except GestureError:
        raise
    except Exception as e:  # MediaPipe's RuntimeErrors: one video fails, not the batch
        raise GestureError(f'{path}: tracking failed ({type(e).__name__}: {e})') from None


def _track_all(todo, out_dir, options, jobs, progress, records, report, previews):
    """
    Track ``todo`` [(path, name, VideoInfo)] in worker processes; fill ``records``.

    Each video is finished (clips, record, preview) as soon as all its segments are in.
    Return (frames tracked, seconds spent on previews).
    """
    parts = 1 if len(todo) >= jobs else math.ceil(jobs / len(todo))
    plan, paths = {}, {}
    for path, name, info in todo:
        ranges = extract.segments(info.n_frames, parts, MIN_SEGMENT_FRAMES)
        ranges[-1] = (ranges[-1][0], None)          # the last one reads to the real end
        plan[name] = [(info, a, b, options.face_model, options.max_width) for a, b in ranges]
        paths[name] = (path, info)
    pending = {name: [] for name in plan}
    seconds = {name: 0.0 for name in plan}
    context = multiprocessing.get_context('spawn')
    queue = context.Queue()
    bar = tqdm(total=sum(info.n_frames for _, _, info in todo), unit='frame', desc='annotate',
               file=sys.stderr, disable=not progress, smoothing=0.1)
    drain = threading.Thread(target=_drain, args=(queue, bar), daemon=True)
    drain.start()
    pool = ProcessPoolExecutor(max_workers=min(jobs, sum(map(len, plan.values()))),
                               mp_context=context, initializer=_init_worker,
                               initargs=(queue, os.path.join(out_dir, LOG)))
    tracked, preview_seconds = 0, 0.0
    try:
        futures = {pool.submit(_track_segment, job): name
                   for name, segment_jobs in plan.items() for job in segment_jobs}
        for future in as_completed(futures):
            name = futures[future]
            if name in records:                  # failed already (another segment)
                continue
            path, info = paths[name]
            try:
                tracks, took = _segment_tracks(future, path)
                tracked += len(tracks)
                seconds[name] += took
                pending[name].append(tracks)
                if len(pending[name]) < len(plan[name]):
                    continue
                tracks = extract.Tracks.concatenate(pending.pop(name))
                records[name], clip_parts = finish_video(path, name, tracks, out_dir, options,
                                                         seconds[name])
                if name in previews:
                    from gesture_node.data.annotate import preview
                    t0 = time.perf_counter()
                    preview.write_preview(info, tracks, clip_parts, previews[name],
                                          progress=progress)
                    preview_seconds += time.perf_counter() - t0
                    records[name]['preview'] = previews[name]
            except GestureError as e:
                records[name] = _failed(path, name, e)
                report(str(e))
                for other, owner in futures.items():
                    if owner == name:
                        other.cancel()
    except KeyboardInterrupt:
        for process in list((getattr(pool, '_processes', None) or {}).values()):
            process.terminate()             # do not wait for the segments being tracked
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown()
    finally:
        queue.put(None)
        drain.join(timeout=5)
        bar.close()
    return tracked, preview_seconds


def _write_dataset_json(out_dir, options):
    videos = []
    for entry in sorted(os.listdir(out_dir)):
        record = _read_record(os.path.join(out_dir, entry))
        if record and record.get('status') == 'ok':
            videos.append({k: record[k] for k in ('name', 'video', 'minutes', 'kept_minutes',
                                                  'dropped_minutes', 'face_source')})
    _write_json(os.path.join(out_dir, 'dataset.json'), {
        'made_by': 'gesture annotate', 'tracker': TRACKER,
        'method': 'Habibie et al. 2021, section 3.1: confidence filtering, cubic interpolation '
                  f'of gaps up to {postprocess.MAX_GAP} video frames, Gaussian smoothing '
                  f'sigma {postprocess.SMOOTH_S:g} s, {frames.FPS} Hz, loudness-normalised '
                  '16 kHz audio',
        'licence': options.licence, 'options': options.key(), 'videos': videos})


def summary_table(records):
    """Format the per-video summary: status, minutes kept and dropped, clips, coverage, notes."""
    rows = [('video', 'status', 'min', 'kept', 'dropped', 'clips', 'body', 'hands L/R', 'face',
             'note')]
    for name, r in records.items():
        if r['status'] == 'failed':
            rows.append((name, 'failed', '', '', '', '', '', '', '', r['reason']))
            continue
        t = r['tracked']
        rows.append((name, 'done before' if r['status'] == 'skipped' else 'ok',
                     f'{r["minutes"]:.2f}', f'{r["kept_minutes"]:.2f}',
                     f'{r["dropped_minutes"]:.2f}', str(len(r['clips'])), f'{t["body"]:.0%}',
                     f'{t["left_hand"]:.0%}/{t["right_hand"]:.0%}', f'{t["face"]:.0%}',
                     r.get('note', '')))
    ok = [r for r in records.values() if r['status'] != 'failed']
    rows.append(('total', f'{len(ok)}/{len(records)} ok',
                 f'{sum(r["minutes"] for r in ok):.2f}',
                 f'{sum(r["kept_minutes"] for r in ok):.2f}',
                 f'{sum(r["dropped_minutes"] for r in ok):.2f}',
                 str(sum(len(r['clips']) for r in ok)), '', '', '', ''))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
    return '\n'.join('  '.join(cell.ljust(w) for cell, w in zip(row, widths)) + '  ' + row[-1]
                     for row in rows).rstrip()


def add_arguments(parser):
    """Add the ``gesture annotate VIDEO... -o DIR`` arguments to ``parser``."""
    parser.add_argument('videos', nargs='+', metavar='VIDEO',
                        help='videos of one person talking (any format ffmpeg reads)')
    parser.add_argument('-o', '--output', required=True, metavar='DIR',
                        help='dataset folder for the clips (NAME/clip_*.npz per video)')
    parser.add_argument('--face-model', metavar='F.task',
                        help='MediaPipe face landmarker with blendshapes (e.g. '
                             'face_landmarker_v2_with_blendshapes.task); without it the face '
                             'is estimated from the face mesh by geometry')
    parser.add_argument('--jobs', type=int, default=1, metavar='J',
                        help='tracking worker processes (default 1)')
    parser.add_argument('--preview', metavar='OUT.mp4',
                        help='also write the video with the tracks drawn on it beside the 3D '
                             'character (several videos: OUT_NAME.mp4 each)')
    parser.add_argument('--subject', help="speaker name for the clips' meta (default: the "
                                          'video name)')
    parser.add_argument('--licence', default=Options.licence,
                        help="licence of the videos, copied into every clip's meta")
    parser.add_argument('--tracked-lengths', action='store_true',
                        help="keep the tracker's bone lengths instead of the canonical "
                             "skeleton's (default: canonical, as the other importers)")
    parser.add_argument('--max-width', type=int, default=extract.MAX_WIDTH, metavar='PX',
                        help=f'downscale wider frames before tracking (default '
                             f'{extract.MAX_WIDTH})')
    parser.add_argument('--av-offset', type=float, default=0.0, metavar='SECONDS',
                        help='the sound is SECONDS late against the picture in the files '
                             '(negative: early): move the picture that much later, for videos '
                             'the summary flags as out of step (default 0: the timestamps)')
    parser.add_argument('--force', action='store_true',
                        help='redo videos that an earlier run finished')


def preview_paths(preview, names):
    """Where the preview of each video goes: ``preview`` itself, or OUT_NAME.mp4 for several."""
    if not preview:
        return {}
    if not preview.lower().endswith('.mp4'):
        raise GestureError(f'--preview must name a .mp4 file, not {preview!r}')
    if len(names) == 1:
        return {names[0]: preview}
    stem = preview[:-4]
    return {name: f'{stem}_{name}.mp4' for name in names}


def main(args):
    """Run ``gesture annotate`` with parsed ``args``."""
    if args.max_width < 64:
        raise GestureError(f'--max-width must be at least 64 pixels, got {args.max_width}')
    if not abs(args.av_offset) <= MAX_AV_OFFSET_S:
        raise GestureError(f'--av-offset must be within +-{MAX_AV_OFFSET_S:g} s, got '
                           f'{args.av_offset:g}')
    options = Options(face_model=args.face_model, canonical_lengths=not args.tracked_lengths,
                      max_width=args.max_width, subject=args.subject, licence=args.licence,
                      av_offset=args.av_offset)
    names = video_names(args.videos)
    previews = preview_paths(args.preview, names)

    def report(line):
        tqdm.write(f'gesture annotate: {line}', file=sys.stderr)

    records, stats = annotate(args.videos, args.output, options, jobs=args.jobs,
                              force=True if args.force else (), report=report,
                              previews=previews)
    for name, record in records.items():
        if record.get('preview'):
            print(f'{record["preview"]}: preview of {name}', file=sys.stderr)
    print(summary_table(records))
    if stats['frames']:
        print(f'tracked {stats["frames"]} frames in {stats["seconds"]:.1f} s '
              f'({stats["frames_per_second"]:.1f} frames/s with {args.jobs} job(s))')
    failed = [r for r in records.values() if r['status'] == 'failed']
    if failed:
        raise GestureError(f'{len(failed)} of {len(records)} videos failed (reasons above)')
