"""Reference values for unigesture-features' built-in "mel" front end, computed with librosa.

Run by hand (CI never runs Python; the tests read the committed fixtures):
    /work/venv-sci/bin/python scripts/features_reference.py
Writes into crates/features/tests/fixtures/, for each clip NAME:
    NAME.wav        the input, 16 kHz mono 16-bit PCM
    NAME.f32        expected features, raw little-endian float32, frames x 84, row-major
    NAME.json       shape, column layout, parameters, librosa/numpy versions
Everything is computed in float64 from x = int16 / 32768 (the decoder's conversion).

Columns (84), one frame per 10 ms hop, frame t centred on sample 160 t, frames = 1 + n // 160:
  0..80  log-mel: librosa.power_to_db(librosa.feature.melspectrogram(y, sr=16000, n_fft=512,
         win_length=400, hop_length=160, window="hann", center=True, pad_mode="constant",
         power=2.0, n_mels=80, fmin=0, fmax=8000, htk=False, norm="slaney"), ref=1.0,
         amin=1e-10, top_db=None)   i.e. 10*log10(max(1e-10, mel power)), in dB
  80     energy: librosa.amplitude_to_db(librosa.feature.rms(y, frame_length=400,
         hop_length=160, center=True, pad_mode="constant"), ref=1.0, amin=1e-5, top_db=None)
  81     f0 (Hz): librosa.yin(y, fmin=60, fmax=500, sr=16000, frame_length=1024,
         hop_length=160, trough_threshold=0.1, center=True, pad_mode="constant")
  82     voicing: 1 - clip(d'(tau), 0, 1), d' the cumulative mean normalised difference at the
         integer lag yin picked (recomputed here with numpy, following librosa.yin's steps)
  83     onset strength: librosa.onset.onset_strength(S=<columns 0..80>, sr=16000, n_fft=512,
         hop_length=160, lag=1, max_size=1, center=True) (spectral flux on the dB log-mel,
         positive part, mean over bins; librosa's centring shifts it by 2 frames)
"""
import json
import os

import librosa
import numpy as np
import soundfile as sf

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "crates", "features", "tests", "fixtures")
SRC = "/usr/share/pocketsphinx/test/data/librivox/sense_and_sensibility_01_austen_64kb-0880.wav"

SR, N_FFT, WIN, HOP, N_MELS = 16000, 512, 400, 160, 80
FMIN_F0, FMAX_F0, YIN_FRAME, TROUGH = 60.0, 500.0, 1024, 0.1


def yin_voicing(y):
    """1 - d'(tau*) at the integer lag tau* that librosa.yin selects (same steps as librosa)."""
    yp = np.pad(y, (YIN_FRAME // 2, YIN_FRAME // 2), mode="constant")
    frames = librosa.util.frame(yp, frame_length=YIN_FRAME, hop_length=HOP)
    min_p = int(np.floor(SR / FMAX_F0))
    max_p = min(int(np.ceil(SR / FMIN_F0)), YIN_FRAME - 1)
    # Difference function as librosa 0.11 computes it: d(k) = 2 (r(0) - r(k)) - sum_{m<k} y(m)^2
    # for k >= 2, d(1) = 2 (r(0) - r(1)) (librosa zeroes the first cumulative-energy entry).
    n_pad = 2 * YIN_FRAME
    spec = np.fft.rfft(frames, n=n_pad, axis=0)
    acf = np.fft.irfft(np.abs(spec) ** 2, n=n_pad, axis=0)[: max_p + 1]
    energy = np.cumsum(frames**2, axis=0)
    energy[0] = 0.0
    d = np.zeros((max_p + 1, frames.shape[1]))
    d[1:] = 2 * (acf[0:1] - acf[1:]) - energy[:max_p]
    cummean = np.cumsum(d[1:], axis=0) / np.arange(1, max_p + 1)[:, None]
    cmndf = d[min_p:] / (cummean[min_p - 1 : max_p] + np.finfo(np.float64).tiny)
    n = cmndf.shape[0]
    trough = np.zeros_like(cmndf, dtype=bool)
    trough[1:-1] = (cmndf[1:-1] < cmndf[:-2]) & (cmndf[1:-1] <= cmndf[2:])
    trough[0] = cmndf[0] < cmndf[1]
    trough[-1] = cmndf[-1] < cmndf[-2]
    thr = trough & (cmndf < TROUGH)
    idx = np.where(thr.any(axis=0), np.argmax(thr, axis=0), np.argmin(cmndf, axis=0))
    assert n == max_p - min_p + 1
    # Same d' as librosa's own (private) helper, so the voicing belongs to librosa.yin's f0.
    ref = librosa.core.pitch._cumulative_mean_normalized_difference(frames, min_p, max_p)
    assert np.allclose(cmndf, ref, rtol=1e-9, atol=1e-12), np.abs(cmndf - ref).max()
    return 1.0 - np.clip(cmndf[idx, np.arange(cmndf.shape[1])], 0.0, 1.0)


def features(y):
    S = librosa.feature.melspectrogram(
        y=y, sr=SR, n_fft=N_FFT, win_length=WIN, hop_length=HOP, window="hann", center=True,
        pad_mode="constant", power=2.0, n_mels=N_MELS, fmin=0.0, fmax=SR / 2, htk=False,
        norm="slaney", dtype=np.float64)
    logmel = librosa.power_to_db(S, ref=1.0, amin=1e-10, top_db=None)
    rms = librosa.feature.rms(y=y, frame_length=WIN, hop_length=HOP, center=True,
                              pad_mode="constant", dtype=np.float64)
    energy = librosa.amplitude_to_db(rms, ref=1.0, amin=1e-5, top_db=None)[0]
    f0 = librosa.yin(y, fmin=FMIN_F0, fmax=FMAX_F0, sr=SR, frame_length=YIN_FRAME,
                     hop_length=HOP, trough_threshold=TROUGH, center=True, pad_mode="constant")
    voicing = yin_voicing(y)
    onset = librosa.onset.onset_strength(S=logmel, sr=SR, n_fft=N_FFT, hop_length=HOP, lag=1,
                                         max_size=1, center=True)
    T = 1 + len(y) // HOP
    for name, a in [("logmel", logmel.T), ("energy", energy), ("f0", f0), ("voicing", voicing),
                    ("onset", onset)]:
        assert a.shape[0] == T, (name, a.shape, T)
    return np.concatenate([logmel.T, energy[:, None], f0[:, None], voicing[:, None],
                           onset[:, None]], axis=1)


def write(name, x_int16):
    sf.write(os.path.join(OUT, name + ".wav"), x_int16, SR, subtype="PCM_16")
    y = x_int16.astype(np.float64) / 32768.0
    F = features(y)
    F.astype("<f4").tofile(os.path.join(OUT, name + ".f32"))
    meta = {
        "frames": int(F.shape[0]), "dim": int(F.shape[1]), "samples": int(len(y)),
        "columns": {"logmel_db": [0, 80], "energy_db": [80, 81], "f0_hz": [81, 82],
                    "voicing": [82, 83], "onset": [83, 84]},
        "params": {"sr": SR, "n_fft": N_FFT, "win_length": WIN, "hop_length": HOP,
                   "n_mels": N_MELS, "mel": "slaney", "yin_fmin": FMIN_F0, "yin_fmax": FMAX_F0,
                   "yin_frame_length": YIN_FRAME, "trough_threshold": TROUGH},
        "source": os.path.basename(SRC), "librosa": librosa.__version__, "numpy": np.__version__,
    }
    with open(os.path.join(OUT, name + ".json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(name, F.shape, "voiced frames:", int((F[:, 82] > 0.9).sum()))


def main():
    os.makedirs(OUT, exist_ok=True)
    x, sr = sf.read(SRC, dtype="int16")
    assert sr == SR
    write("speech", x)  # 2.99 s of real speech (public-domain LibriVox reading)
    # Edge case: 0.2 s of digital silence, then 0.3 s of speech, length not a multiple of the hop.
    short = np.concatenate([np.zeros(3200, dtype=np.int16), x[8000:8000 + 4837]])
    write("short_silence", short)


if __name__ == "__main__":
    main()
