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
Speech for the synthetic corpus: espeak-ng utterances with per-phoneme timing and stress.

The espeak-ng library (``libespeak-ng.so.1``, the one behind the ``espeak-ng`` command) is
driven through ctypes in synchronous mode: the audio comes back through a callback at the
voice's rate (22050 Hz), together with espeak-ng's own phoneme events, each stamped with the
audio position (ms) at which the synthesiser started that phoneme. That is the timing method:
no forced alignment, the phoneme onsets are where the synthesiser put them. ``timing_errors``
measures them against the audio energy at every pause/speech boundary (onsets and offsets).
Lexical stress (primary ``'``, secondary ``,``) comes from espeak_TextToPhonemes on the same
text and is attached to the timed phonemes by sequence alignment of the phoneme names.

Bit-exactness: the samples equal ``espeak-ng -w out.wav -v VOICE -s RATE -p PITCH -a AMP TEXT``
for the first utterance of a process. espeak-ng keeps synthesiser state from one utterance
to the next (pitch-period phase, noise generator), so a sequence of utterances is
reproducible only from a fresh process: the corpus builder synthesises each clip in its own.
"""

import ctypes
import ctypes.util
from dataclasses import dataclass, field
import difflib

import numpy as np

from gesture_node.errors import GestureError

# Accents (espeak-ng language voices) and voice variants (espeak-ng-data/voices/!v) used by
# the corpus: the human-sounding ones, not whisper/croak/robot effects.
# ('en' is espeak-ng's British English voice: by name, 'en-gb' is only a language.)
ACCENTS = (
    'en-us', 'en', 'en-gb-x-rp', 'en-gb-scotland', 'en-gb-x-gbclan', 'en-gb-x-gbcwmd',
    'en-029', 'en-us-nyc',
)
VARIANTS = (
    '', 'm1', 'm2', 'm3', 'm4', 'm5', 'm6', 'm7', 'f1', 'f2', 'f3', 'f4', 'f5',
    'klatt', 'klatt2', 'klatt3', 'Andy', 'annie', 'belinda', 'david', 'edward', 'linda',
    'michael', 'paul', 'steph', 'travis', 'robert', 'max', 'adam',
)

_EVENT_WORD, _EVENT_PHONEME = 1, 7
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INIT_PHONEME_EVENTS = 0x0001
_CHARS_UTF8, _PHONEMES, _ENDPAUSE = 0x1, 0x100, 0x1000   # the flags the espeak-ng CLI uses
_RATE, _VOLUME, _PITCH, _RANGE = 1, 2, 3, 4
_STRESS_MARKS = {"'": 2, ',': 1}


class _EventId(ctypes.Union):
    _fields_ = [('number', ctypes.c_int), ('name', ctypes.c_char_p),
                ('string', ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    """espeak_EVENT of speak_lib.h."""

    _fields_ = [('type', ctypes.c_int), ('unique_identifier', ctypes.c_uint),
                ('text_position', ctypes.c_int), ('length', ctypes.c_int),
                ('audio_position', ctypes.c_int), ('sample', ctypes.c_int),
                ('user_data', ctypes.c_void_p), ('id', _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_Event))


@dataclass
class Phoneme:
    """One phoneme of an utterance: espeak-ng mnemonic, [start, end) in seconds, stress."""

    name: str
    start: float
    end: float
    stress: int = 0      # 2 primary, 1 secondary, 0 none
    word: int = -1       # index into Utterance.words, -1 for pauses

    @property
    def is_pause(self):
        """Whether this is one of espeak-ng's pause phonemes (``_``, ``_:``, ``_!``...)."""
        return self.name.startswith('_')


@dataclass
class Utterance:
    """Audio of one synthesised text with its timed phonemes and words."""

    text: str
    audio: np.ndarray            # float32 in [-1, 1]
    sample_rate: int
    phonemes: list
    words: list = field(default_factory=list)   # (start s, word text)
    stress_matched: float = 1.0  # fraction of phonemes whose stress came from the lexicon

    @property
    def duration(self):
        """Length of the audio in seconds."""
        return self.audio.size / self.sample_rate

    def speech_span(self):
        """(first speech onset, last speech offset) in seconds."""
        spoken = [p for p in self.phonemes if not p.is_pause]
        if not spoken:
            return (0.0, 0.0)
        return spoken[0].start, spoken[-1].end


class Espeak:
    """The espeak-ng library of this process, synthesising to memory with phoneme events."""

    def __init__(self):
        name = ctypes.util.find_library('espeak-ng') or 'libespeak-ng.so.1'
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            raise GestureError('espeak-ng is not installed (apt install espeak-ng)') from None
        lib.espeak_Initialize.restype = ctypes.c_int
        lib.espeak_Info.restype = ctypes.c_char_p
        lib.espeak_Info.argtypes = [ctypes.POINTER(ctypes.c_char_p)]
        lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        lib.espeak_TextToPhonemes.restype = ctypes.c_char_p
        lib.espeak_TextToPhonemes.argtypes = [ctypes.POINTER(ctypes.c_char_p), ctypes.c_int,
                                              ctypes.c_int]
        self.sample_rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                                 _INIT_PHONEME_EVENTS)
        if self.sample_rate <= 0:
            raise GestureError('espeak-ng could not start (is espeak-ng-data installed?)')
        data = ctypes.c_char_p()
        self.version = lib.espeak_Info(ctypes.byref(data)).decode()
        self.data_path = (data.value or b'').decode()
        self._lib = lib
        self._chunks, self._events = [], []
        self._callback = _CALLBACK(self._collect)   # keep a reference: C holds the pointer
        lib.espeak_SetSynthCallback(self._callback)

    def _collect(self, wav, n, events):
        if wav and n > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        i = 0
        while events[i].type != 0:
            e = events[i]
            if e.type == _EVENT_PHONEME:
                self._events.append(('phoneme', e.audio_position, e.id.string.decode()))
            elif e.type == _EVENT_WORD:
                self._events.append(('word', e.audio_position, (e.text_position, e.length)))
            i += 1
        return 0

    def synthesize(self, text, voice='en-us', rate=175, pitch=50, pitch_range=50,
                   amplitude=100):
        """
        Speak ``text``; return an Utterance.

        ``voice`` is an espeak-ng voice name, optionally with a variant (``en-gb+f3``),
        ``rate`` words per minute (80-450), ``pitch`` and ``pitch_range`` 0-100,
        ``amplitude`` 0-200 (the ``-v -s -p -a`` options of the espeak-ng command).
        """
        if not text or not text.strip():
            raise GestureError('cannot synthesise an empty text')
        lib = self._lib
        if lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise GestureError(f'espeak-ng has no voice {voice!r} (see espeak-ng --voices=en)')
        for name, parameter, value, low, high in (
                ('rate', _RATE, rate, 80, 450), ('pitch', _PITCH, pitch, 0, 100),
                ('pitch_range', _RANGE, pitch_range, 0, 100),
                ('amplitude', _VOLUME, amplitude, 0, 200)):
            if not low <= value <= high:
                raise GestureError(f'espeak-ng {name} {value} outside [{low}, {high}]')
            lib.espeak_SetParameter(parameter, int(value), 0)
        self._chunks.clear()
        self._events.clear()
        encoded = text.encode()
        status = lib.espeak_Synth(encoded, len(encoded) + 1, 0, 1, 0,
                                  _CHARS_UTF8 | _PHONEMES | _ENDPAUSE, None, None)
        lib.espeak_Synchronize()
        if status != 0 or not self._chunks:
            raise GestureError(f'espeak-ng failed to synthesise {text[:40]!r}')
        audio = np.concatenate(self._chunks).astype(np.float32) / 32768.0
        phonemes, words = self._timeline(text, audio.size / self.sample_rate)
        matched = _attach_stress(phonemes, self.lexical_phonemes(text))
        return Utterance(text, audio, self.sample_rate, phonemes, words, matched)

    def _timeline(self, text, duration):
        """Turn the collected events into Phoneme and word lists."""
        phonemes, words = [], []
        for kind, ms, value in self._events:
            if kind == 'word':
                start, length = value          # characters, counted from 1
                word = text[start - 1:start - 1 + length]
                if word:   # espeak-ng can report a word past the end of the text (voice variants)
                    words.append((ms / 1000.0, word))
            elif value:
                phonemes.append(Phoneme(value, ms / 1000.0, duration,
                                        word=-1 if value.startswith('_') else len(words) - 1))
        for a, b in zip(phonemes, phonemes[1:]):
            a.end = b.start
        return [p for p in phonemes if p.end > p.start or p is phonemes[-1]], words

    def lexical_phonemes(self, text):
        """Return [(phoneme, stress)] of ``text`` from espeak_TextToPhonemes, clause by clause."""
        buffer = ctypes.create_string_buffer(text.encode())
        pointer = ctypes.c_char_p(ctypes.addressof(buffer))
        out = []
        while pointer.value:
            clause = self._lib.espeak_TextToPhonemes(ctypes.byref(pointer), _CHARS_UTF8,
                                                     ord('|') << 8)
            for word in (clause or b'').decode().split():
                for token in word.split('|'):
                    stress = 0
                    while token and token[0] in "',%=":
                        stress = max(stress, _STRESS_MARKS.get(token[0], 0))
                        token = token[1:]
                    if token:
                        out.append((token, stress))
        return out


def _attach_stress(phonemes, lexical):
    """Copy lexical stress onto the timed phonemes; return the fraction matched."""
    spoken = [p for p in phonemes if not p.is_pause]
    matcher = difflib.SequenceMatcher(None, [p.name for p in spoken], [n for n, _ in lexical],
                                      autojunk=False)
    matched = 0
    for block in matcher.get_matching_blocks():
        for k in range(block.size):
            spoken[block.a + k].stress = lexical[block.b + k][1]
        matched += block.size
    return matched / max(1, len(spoken))


_ENGINE = None


def engine():
    """Return the process's Espeak (espeak-ng is a process-global library)."""
    global _ENGINE
    if _ENGINE is None:
        _ENGINE = Espeak()
    return _ENGINE


def timing_errors(utterance, threshold_db=-40.0, quiet_db=-50.0, window_s=0.005,
                  search_s=0.1):
    """
    Measure phoneme timing against the audio: return (onset errors, offset errors) in seconds.

    The audio level is taken in 5 ms frames, in dB relative to the loudest frame. At every
    pause -> speech boundary whose pause is really quiet (median level below ``quiet_db``)
    the audio onset is the first frame above ``threshold_db`` after the pause's first frame
    below it (within ``search_s`` of the event); at every speech -> quiet pause boundary the
    audio offset is the end of the last frame above it before the pause's last frame below
    it. Error = event time - audio time (positive: the event is late).
    """
    x = utterance.audio.astype(np.float64)
    hop = max(1, int(round(window_s * utterance.sample_rate)))
    n = x.size // hop
    if n == 0:
        return np.zeros(0), np.zeros(0)
    rms = np.sqrt((x[:n * hop].reshape(n, hop) ** 2).mean(axis=1))
    level = 20 * np.log10(np.maximum(rms / max(rms.max(), 1e-12), 1e-6))

    def frames_(a, b):
        """Level of the frames that lie wholly within [a, b] seconds."""
        return level[max(0, int(np.ceil(a / window_s - 1e-9))):max(0, int(b / window_s))]

    def quiet(a, b):
        span = frames_(a, b)
        return span.size > 0 and np.median(span) < quiet_db

    onsets, offsets = [], []
    # runs of consecutive pause phonemes (espeak-ng often emits '_:' then '_') act as one
    ph = []
    for p in utterance.phonemes:
        if ph and p.is_pause and ph[-1].is_pause:
            ph[-1] = Phoneme('_', ph[-1].start, p.end)
        else:
            ph.append(p)
    for prev, cur, nxt in zip([None] + ph[:-1], ph, ph[1:] + [None]):
        if cur.is_pause:
            continue
        # onset: the first loud frame after the pause's first quiet one (the previous speech
        # may ring into a short pause); offset: the last loud frame before the last quiet one
        t = cur.start
        a = t - search_s if prev is None else max(prev.start, t - search_s)
        if prev is None or (prev.is_pause and quiet(a, t - 0.01)):
            lo = max(0, int(np.ceil(a / window_s - 1e-9)))
            loud = frames_(lo * window_s, t + search_s) > threshold_db
            first_quiet = int(np.argmin(loud))
            above = np.flatnonzero(loud[first_quiet:])
            if above.size and not loud[first_quiet]:
                onsets.append(t - (lo + first_quiet + above[0]) * window_s)
        t = cur.end
        b = t + search_s if nxt is None else min(nxt.end, t + search_s)
        if nxt is None or (nxt.is_pause and quiet(t + 0.01, b)):
            lo = max(0, int(np.ceil((t - search_s) / window_s - 1e-9)))
            loud = frames_(lo * window_s, b) > threshold_db
            quiet_frames = np.flatnonzero(~loud)
            above = np.flatnonzero(loud[:quiet_frames[-1]]) if quiet_frames.size else []
            if len(above):
                offsets.append(t - (lo + above[-1] + 1) * window_s)
    return np.array(onsets), np.array(offsets)
