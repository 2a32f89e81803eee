"""PC audio: tones, WAV loading, resampling to the robot's 16 kHz, PortAudio on ALSA's null and
file devices (no sound card needed), the clear failures without PortAudio or a device, and
``aibo tone``/``aibo listen``/``aibo say`` end to end against the emulator."""

from __future__ import annotations

import io
import os
import re
import socket
import subprocess
import sys
import wave
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aibo_driver.pcaudio import sound as audio
from aibo_driver.perception.perceiver import band_power, power_spectrum
from emulator.urbi.server import Emulator

REPO = Path(__file__).resolve().parents[2]


def peak_hz(samples: np.ndarray, rate: int) -> float:
    freqs, power = power_spectrum(samples.reshape(len(samples), -1).astype(np.int16), rate)
    return float(freqs[np.argmax(power[:, 0])])


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x, np.float64) ** 2)))


def write_wav(path: Path, samples: np.ndarray, rate: int, width: int = 2) -> None:
    """A PCM WAV with ``width`` bytes per sample from int16 (N, C) values (scaled up for 24/32)."""
    x = samples.reshape(len(samples), -1)
    if width == 1:
        raw = ((x.astype(np.int32) >> 8) + 128).astype(np.uint8).tobytes()
    else:
        wide = x.astype("<i4") << 16  # the int16 value in the top bytes
        raw = wide.view(np.uint8).reshape(-1, 4)[:, 4 - width :].tobytes()
    with wave.open(str(path), "wb") as w:
        w.setnchannels(x.shape[1])
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(raw)


# ---------------------------------------------------------------------------- signals


def test_tone_has_the_frequency_volume_and_length_asked_for() -> None:
    x = audio.tone(2000.0, 0.5, volume=0.25, rate=16000)
    assert x.dtype == np.int16 and x.shape == (8000,)
    assert peak_hz(x[1000:1512], 16000) == pytest.approx(2000.0, abs=16)
    assert np.abs(x).max() == pytest.approx(0.25 * 32767, rel=0.01)
    assert abs(int(x[0])) < 50 and abs(int(x[-1])) < 50  # faded in and out: no click


def test_tone_blocks_are_one_continuous_sine() -> None:
    blocks = audio.tone_blocks(1000.0, 0.5, 16000, block=100)
    joined = np.concatenate([next(blocks) for _ in range(50)]).astype(np.float64)
    t = np.arange(5000) / 16000
    assert np.abs(joined - 0.5 * 32767 * np.sin(2 * np.pi * 1000 * t)).max() <= 1.0


@pytest.mark.parametrize(("freq", "volume"), [(0.0, 0.5), (8000.0, 0.5), (1000.0, 1.5)])
def test_tone_rejects_impossible_settings(freq: float, volume: float) -> None:
    with pytest.raises(ValueError):
        audio.tone(freq, 1.0, volume=volume, rate=16000)


# ---------------------------------------------------------------------------- WAV files


@pytest.mark.parametrize("width", [1, 2, 3, 4])
@pytest.mark.parametrize("channels", [1, 2])
def test_load_wav_reads_every_pcm_width(tmp_path: Path, width: int, channels: int) -> None:
    rng = np.random.default_rng(width * 10 + channels)
    x = rng.integers(-32768, 32767, size=(300, channels)).astype(np.int16)
    if width == 1:  # 8-bit WAV keeps only the top byte
        x = (x >> 8 << 8).astype(np.int16)
    path = tmp_path / "clip.wav"
    write_wav(path, x, 22050, width)
    samples, rate = audio.load_wav(path)
    assert rate == 22050 and samples.dtype == np.int16
    assert np.array_equal(samples, x)


def test_load_wav_refuses_what_is_not_a_pcm_wav(tmp_path: Path) -> None:
    text = tmp_path / "notes.wav"
    text.write_text("not a wav")
    with pytest.raises(audio.AudioFormatError, match="not a PCM WAV"):
        audio.load_wav(text)
    # IEEE float WAV (format tag 3): valid RIFF, but not PCM
    write_wav(tmp_path / "ok.wav", np.zeros(10, np.int16), 8000)
    data = bytearray((tmp_path / "ok.wav").read_bytes())
    data[20:22] = (3).to_bytes(2, "little")
    floaty = tmp_path / "float.wav"
    floaty.write_bytes(bytes(data))
    with pytest.raises(audio.AudioFormatError):
        audio.load_wav(floaty)
    with pytest.raises(audio.AudioFormatError, match="cannot read"):
        audio.load_wav(tmp_path / "missing.wav")


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 60))
def test_load_wav_fuzz_gives_samples_or_a_typed_error(tmp_path_factory, junk: bytes, cut: int):
    # a real header with random bytes after it, or cut short, or pure junk
    header = io.BytesIO()
    with wave.open(header, "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(b"\x01\x02\x03\x04" * 8)
    for blob in (header.getvalue()[:cut] + junk, junk, header.getvalue() + junk):
        path = tmp_path_factory.mktemp("fuzz") / "x.wav"
        path.write_bytes(blob)
        try:
            samples, rate = audio.load_wav(path)
        except audio.AudioFormatError:
            continue
        assert samples.dtype == np.int16 and samples.ndim == 2 and rate > 0


# ---------------------------------------------------------------------------- resampling


def test_resample_keeps_a_tone_and_its_level() -> None:
    t = np.arange(44100) / 44100
    x = 10000 * np.sin(2 * np.pi * 1000 * t)
    y = audio.resample(x, 44100, 16000)
    assert y.shape == (16000,)
    assert peak_hz(np.round(y[4000:4512]).astype(np.int16), 16000) == pytest.approx(1000, abs=16)
    assert rms(y) == pytest.approx(rms(x), rel=0.01)
    expected = 10000 * np.sin(2 * np.pi * 1000 * np.arange(16000) / 16000)
    assert np.abs(y[800:-800] - expected[800:-800]).max() < 50  # in phase, not just in pitch


def test_resample_removes_what_the_robot_cannot_play() -> None:
    t = np.arange(48000) / 48000
    x = 10000 * np.sin(2 * np.pi * 11000 * t)  # above 16 kHz's Nyquist: would alias to 5 kHz
    y = audio.resample(x, 48000, 16000)
    assert rms(y[1600:-1600]) < 0.01 * rms(x)


def test_to_robot_speaker_mixes_down_and_resamples() -> None:
    t = np.arange(22050) / 22050
    left = 8000 * np.sin(2 * np.pi * 440 * t)
    stereo = np.stack([left, left], axis=1).astype(np.int16)
    y = audio.to_robot_speaker(stereo, 22050)
    assert y.dtype == np.int16 and y.shape == (16000,)
    assert rms(y) == pytest.approx(rms(left), rel=0.02)
    with pytest.raises(audio.AudioFormatError):
        audio.to_robot_speaker(stereo.astype(np.float32), 22050)


# ---------------------------------------------------------------------------- PortAudio


def _env(home: Path) -> dict[str, str]:
    env = dict(os.environ, HOME=str(home), PYTHONPATH=str(REPO))
    env.pop("ALSA_CONFIG_PATH", None)
    return env


@pytest.fixture
def null_home(tmp_path: Path) -> Path:
    """A HOME whose ALSA default device is ``null``: plays and records without sound hardware."""
    (tmp_path / ".asoundrc").write_text("pcm.!default { type null }\n")
    return tmp_path


def python(home: Path, script: str) -> subprocess.CompletedProcess[str]:
    """Run ``script`` in a fresh interpreter with ``home`` as HOME (see :func:`_env`)."""
    return subprocess.run(
        [sys.executable, "-c", script],
        env=_env(home),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def aibo(home: Path, *args: str, prelude: str = "") -> subprocess.CompletedProcess[str]:
    """Run the audio CLI in a subprocess (PortAudio reads the ALSA config when it starts)."""
    code = f"{prelude}\nimport sys\nfrom aibo_driver.pcaudio.cli import main\n"
    code += f"sys.exit(main({list(args)!r}))"
    return python(home, code)


@pytest.fixture
def speaker_file(tmp_path: Path) -> tuple[Path, Path]:
    """A HOME whose ALSA default device writes what is played to a raw file (and discards it):
    (home, file). The samples land there exactly as PortAudio played them, int16 interleaved."""
    home = tmp_path / "home"
    home.mkdir()
    played = tmp_path / "played.raw"
    (home / ".asoundrc").write_text(
        f'pcm.!default {{ type file slave.pcm "null" file "{played}" format "raw" }}\n'
    )
    return home, played


def test_aibo_tone_plays_the_tone_on_the_pc_speaker(speaker_file: tuple[Path, Path]) -> None:
    home, played = speaker_file
    done = aibo(home, "tone", "--seconds", "0.5", "--freq", "1500", "--volume", "0.2")
    assert done.returncode == 0, done.stderr
    assert "played 0.50 s of 1500 Hz" in done.stderr
    x = np.fromfile(played, "<i2")
    rate = round(len(x) / 0.5)  # mono at the device's own rate
    assert rate in (44100, 48000, 16000, 22050, 32000, 96000)
    assert peak_hz(x[rate // 4 : rate // 4 + 2048], rate) == pytest.approx(1500, abs=rate / 2048)
    assert np.abs(x).max() == pytest.approx(0.2 * 32767, rel=0.01)


@pytest.fixture
def microphone_file(tmp_path: Path) -> tuple[Path, int]:
    """A HOME whose ALSA default device records a 1 kHz tone from a raw file: (home, rate)."""
    home = tmp_path / "mic"
    home.mkdir()
    heard = tmp_path / "heard.raw"
    (home / ".asoundrc").write_text(
        f'pcm.!default {{ type file slave.pcm "null" file "/dev/null" infile "{heard}" '
        'format "raw" }\n'
    )
    heard.write_bytes(b"")  # ALSA opens the file before PortAudio lists the device
    probe = python(
        home,
        "import sounddevice as sd\nprint(sd.query_devices(kind='input')['default_samplerate'])",
    )
    rate = round(float(probe.stdout))
    audio.tone(1000.0, 3.0, volume=0.5, rate=rate).tofile(heard)  # mono int16, the device's rate
    return home, rate


def test_play_and_player_on_the_null_device(null_home: Path) -> None:
    script = """
import numpy as np
from aibo_driver.pcaudio import sound as audio
audio.play(audio.tone(440.0, 0.2), audio.ROBOT_RATE)
with audio.Player(16000, 2) as out:
    out.write(np.zeros((512, 2), np.int16))
print("ok")
"""
    done = python(null_home, script)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_record_reads_the_pc_microphone(microphone_file: tuple[Path, int]) -> None:
    home, rate = microphone_file
    script = """
import numpy as np
from aibo_driver.pcaudio import sound as audio
samples, rate = audio.record(0.5)
np.save("rec.npy", samples)
print(rate)
"""
    done = subprocess.run(
        [sys.executable, "-c", script.replace("rec.npy", str(home / "rec.npy"))],
        env=_env(home),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == rate
    x = np.load(home / "rec.npy")
    assert x.shape == (rate // 2, 1) and x.dtype == np.int16
    assert peak_hz(x[rate // 8 : rate // 8 + 2048, 0], rate) == pytest.approx(1000, abs=rate / 2048)
    assert np.abs(x).max() == pytest.approx(0.5 * 32767, rel=0.01)


def test_a_device_that_does_not_exist_is_one_line_and_exit_2(null_home: Path) -> None:
    done = aibo(null_home, "tone", "--seconds", "0.2", "--device", "no-such-sound-card")
    assert done.returncode == 2
    assert "no audio output device" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_no_sound_hardware_at_all_is_one_line_and_exit_2(tmp_path: Path) -> None:
    listed = python(tmp_path, "import sounddevice as sd; print(len(sd.query_devices()))")
    if listed.stdout.strip() != "0":
        pytest.skip("this machine has a sound device; the null-device tests cover it")
    done = aibo(tmp_path, "tone", "--seconds", "0.2")
    assert done.returncode == 2
    assert done.stderr.startswith("aibo tone: no audio output device (default: ")
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr


def test_missing_portaudio_is_one_line_and_exit_2(null_home: Path) -> None:
    # The real sounddevice import, on a machine where the PortAudio library cannot be found.
    hide = (
        "import ctypes.util\n"
        "_find = ctypes.util.find_library\n"
        "ctypes.util.find_library = lambda n: None if 'portaudio' in n else _find(n)\n"
    )
    for args in (["tone"], ["listen", "emulator://"], ["say", "--mic", "emulator://"]):
        done = aibo(null_home, *args, prelude=hide)
        assert done.returncode == 2, (args, done.stderr)
        assert "PortAudio is not installed" in done.stderr and "apt-get install libportaudio2" in (
            done.stderr
        )
        assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_say_refuses_an_unreadable_wav_before_connecting(null_home: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF....WAVEjunk")
    # port 9 (discard) on loopback: if say connected first this would be a link error, exit 1
    done = aibo(null_home, "say", "urbi://127.0.0.1:9", str(bad))
    assert done.returncode == 2
    assert "not a PCM WAV" in done.stderr and "Traceback" not in done.stderr


# ---------------------------------------------------------------------------- against the emulator


@pytest.mark.realtime
def test_aibo_listen_plays_the_robots_microphones(speaker_file: tuple[Path, Path]) -> None:
    home, played = speaker_file
    done = aibo(home, "listen", "emulator://?seed=2", "--seconds", "1")
    assert done.returncode == 0, done.stderr
    assert re.search(r"played 1\.\d\d s of robot audio \(0 chunks missing\)", done.stderr)
    x = np.fromfile(played, "<i2").reshape(-1, 2)  # stereo at the microphones' 16 kHz
    assert len(x) >= audio.ROBOT_RATE
    for ear in (0, 1):  # the play room's tone, in both ears
        assert peak_hz(x[4000:4512, ear], audio.ROBOT_RATE) == pytest.approx(2000, abs=32)


def test_aibo_say_puts_a_wav_on_the_robots_speaker(null_home: Path, tmp_path: Path) -> None:
    clip = tmp_path / "hello.wav"
    write_wav(clip, audio.tone(1000.0, 1.0, volume=0.5, rate=22050), 22050)
    with Emulator(seed=0, lockstep=True) as emu:
        emu.advance(320)
        before = band_power(emu.with_world(lambda w: w.microphone()), audio.ROBOT_RATE, (950, 1050))
        done = aibo(null_home, "say", f"urbi://127.0.0.1:{emu.port}?lockstep=1", str(clip))
        assert done.returncode == 0, done.stderr
        assert "sent 1.00 s" in done.stderr
        assert emu.with_world(lambda w: w.speaker_remaining) == pytest.approx(1.0, abs=0.01)
        emu.advance(320)
        after = band_power(emu.with_world(lambda w: w.microphone()), audio.ROBOT_RATE, (950, 1050))
    assert (after > 1000 * before).all()  # the robot hears itself say it: +30 dB at 1 kHz


def test_aibo_say_mic_sends_a_recording(microphone_file: tuple[Path, int]) -> None:
    home, _ = microphone_file
    with Emulator(seed=0, lockstep=True) as emu:
        emu.advance(320)
        before = band_power(emu.with_world(lambda w: w.microphone()), audio.ROBOT_RATE, (950, 1050))
        url = f"urbi://127.0.0.1:{emu.port}?lockstep=1"
        done = aibo(home, "say", url, "--mic", "--seconds", "0.5")
        assert done.returncode == 0, done.stderr
        assert "sent 0.50 s (0.5 s from the microphone)" in done.stderr
        assert emu.with_world(lambda w: w.speaker_remaining) == pytest.approx(0.5, abs=0.01)
        emu.advance(320)
        after = band_power(emu.with_world(lambda w: w.microphone()), audio.ROBOT_RATE, (950, 1050))
    assert (after > 1000 * before).all()  # the PC microphone's 1 kHz tone, played by the robot


def test_listen_and_say_report_an_unreachable_robot(null_home: Path, tmp_path: Path) -> None:
    clip = tmp_path / "hello.wav"
    write_wav(clip, audio.tone(1000.0, 0.2), audio.ROBOT_RATE)
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for args in (
        ["listen", f"urbi://127.0.0.1:{port}"],
        ["say", f"urbi://127.0.0.1:{port}", str(clip)],
    ):
        done = aibo(null_home, *args)
        assert done.returncode == 1, done.stderr
        assert "Traceback" not in done.stderr and f"aibo {args[0]}:" in done.stderr
