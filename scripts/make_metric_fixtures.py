#!/usr/bin/env python3
"""Reference outputs for crates/eval's metrics (tests/fixtures/metrics.json).

Run with /work/venv-sci/bin/python (numpy, scipy, scikit-learn, librosa). Each case stores its
inputs and what the reference libraries return:
- Frechet distance: the pytorch-fid formula (scipy.linalg.sqrtm of sigma1 @ sigma2, the eps
  offset when the result is not finite, the real part kept).
- CCA: sklearn CCA(n_components=1, scale=True).fit(X, Y).transform(X, Y), np.corrcoef of the
  first pair; the PCA variant projects with sklearn PCA fit on a separate "train" set, and its
  velocity form correlates np.diff of the projections.
- Beat consistency: librosa.onset.onset_detect on an onset envelope, scipy argrelextrema for
  speed minima, then the BC formula of crates/eval/src/metrics/beat.rs in numpy. The filtered
  form ("beat_filtered"): scipy.ndimage.gaussian_filter1d on the speed (sigma 5 frames), minima
  kept where the smoothed speed exceeds 0.1 x a reference speed, sigma 0.1 s.
- Face (LVD eq. 19, L2 eq. 20, velocity LVD), jerk and L1 diversity: numpy.
Inputs are rounded to 6 decimals before computing so the JSON holds them exactly.
"""
import json
import sys
import warnings
from pathlib import Path

import librosa
import numpy as np
import scipy.linalg
from scipy.ndimage import gaussian_filter1d
from scipy.signal import argrelextrema
from sklearn.cross_decomposition import CCA
from sklearn.decomposition import PCA

OUT = Path(__file__).resolve().parent.parent / "crates/eval/tests/fixtures/metrics.json"
rng = np.random.default_rng(20261213)


def r6(a):
    return np.round(np.asarray(a, dtype=np.float64), 6)


def frechet(x1, x2):
    mu1, mu2 = x1.mean(0), x2.mean(0)
    s1, s2 = np.cov(x1, rowvar=False), np.cov(x2, rowvar=False)
    diff = mu1 - mu2
    covmean, _ = scipy.linalg.sqrtm(s1.dot(s2), disp=False)
    if not np.isfinite(covmean).all():
        off = np.eye(s1.shape[0]) * 1e-6
        covmean = scipy.linalg.sqrtm((s1 + off).dot(s2 + off))
    if np.iscomplexobj(covmean):
        covmean = covmean.real
    return float(diff.dot(diff) + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def cca(x, y):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = CCA(n_components=1, scale=True)
        m.fit(x, y)
        xs, ys = m.transform(x, y)
        c = np.corrcoef(xs[:, 0], ys[:, 0])[0, 1]
    return None if not np.isfinite(c) else float(c)


def mouth():
    names = [
        "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
        "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight",
        "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft",
        "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
        "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen", "jawRight",
        "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight",
        "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft",
        "mouthPressRight", "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper",
        "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight",
        "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
        "noseSneerLeft", "noseSneerRight",
    ]
    return names, [i for i, n in enumerate(names) if n.startswith("mouth") or n.startswith("jaw")]


cases = {"frechet": [], "cca": [], "cca_pca": [], "face": [], "beat": [], "motion": [], "beat_filtered": []}

# ---- Frechet distance
def fd_case(name, a, b):
    a, b = r6(a), r6(b)
    cases["frechet"].append({"name": name, "dim": a.shape[1], "real": a.ravel().tolist(),
                             "gen": b.ravel().tolist(), "fd": frechet(a, b)})

fd_case("random", rng.normal(size=(120, 6)), rng.normal(0.3, 1.2, size=(100, 6)))
A = rng.normal(size=(6, 6))
fd_case("correlated", rng.normal(size=(150, 6)) @ A, rng.normal(size=(140, 6)) @ A * 0.8 + 0.5)
B = rng.normal(size=(3, 8))
fd_case("rank_deficient", rng.normal(size=(80, 3)) @ B, rng.normal(size=(90, 3)) @ B + 0.2)
C = np.diag([1, 1, 1, 1, 1e-5])
fd_case("near_singular", rng.normal(size=(100, 5)) @ C, rng.normal(size=(100, 5)) @ C * 1.1)
fd_case("fewer_vectors_than_dims", rng.normal(size=(7, 10)), rng.normal(size=(9, 10)))
x = rng.normal(size=(50, 4))
fd_case("identical", x, x)

# ---- CCA
def cca_case(name, x, y):
    x, y = r6(x), r6(y)
    cases["cca"].append({"name": name, "px": x.shape[1], "py": y.shape[1], "x": x.ravel().tolist(),
                         "y": y.ravel().tolist(), "cca": cca(x, y)})

cca_case("random", rng.normal(size=(100, 6)), rng.normal(size=(100, 5)))
x = rng.normal(size=(120, 5))
cca_case("linear_plus_noise", x, x @ rng.normal(size=(5, 4)) + 0.5 * rng.normal(size=(120, 4)))
t = np.linspace(0, 6, 90)[:, None]
cca_case("sines_shifted", np.sin(t * [1, 2, 3] + 0.3), np.sin(t * [1, 2, 3, 5]))
cca_case("dims_exceed_samples", rng.normal(size=(12, 20)), rng.normal(size=(12, 15)))
xc = rng.normal(size=(40, 5)); xc[:, 2] = 0.1
yc = rng.normal(size=(40, 4)); yc[:, 0] = 3.0; yc[:, 3] = 0.0
cca_case("constant_columns", xc, yc)
cca_case("single_column_y", rng.normal(size=(60, 4)), rng.normal(size=(60, 1)))
x = rng.normal(size=(50, 3))
cca_case("rank_deficient_x", np.hstack([x, x[:, :1] * 2 - x[:, 1:2]]), x @ rng.normal(size=(3, 3)) + rng.normal(size=(50, 3)))
cca_case("self", x, x)
cca_case("all_constant_y", rng.normal(size=(20, 3)), np.ones((20, 2)))

# ---- CCA after PCA fit on a train set
W = rng.normal(size=(4, 12))
train = r6(rng.normal(size=(150, 4)) @ W + 0.1 * rng.normal(size=(150, 12)))
real = r6(rng.normal(size=(80, 4)) @ W + 0.1 * rng.normal(size=(80, 12)))
gen = r6(real + 0.5 * rng.normal(size=real.shape))
pca = PCA(n_components=3).fit(train)
cases["cca_pca"].append({"name": "pca3", "dim": 12, "k": 3, "train": train.ravel().tolist(),
                         "gen": gen.ravel().tolist(), "real": real.ravel().tolist(),
                         "cca": cca(pca.transform(gen), pca.transform(real)),
                         "cca_vel": cca(np.diff(pca.transform(gen), axis=0), np.diff(pca.transform(real), axis=0))})

# ---- face
names, mi = mouth()
for name, g, r in [("random", rng.uniform(size=(30, 51)), rng.uniform(size=(30, 51))),
                   ("smooth", np.clip(np.sin(np.linspace(0, 3, 40)[:, None] * np.arange(1, 52) / 10), 0, 1),
                    np.clip(np.cos(np.linspace(0, 3, 40)[:, None] * np.arange(1, 52) / 12), 0, 1))]:
    g, r = r6(g), r6(r)
    vel = np.abs(np.diff(r[:, mi], axis=0) - np.diff(g[:, mi], axis=0)).mean()
    cases["face"].append({"name": name, "gen": g.ravel().tolist(), "real": r.ravel().tolist(),
                          "lvd": float(np.linalg.norm(r[:, mi] - g[:, mi], axis=1).mean()),
                          "l2": float(np.linalg.norm(r - g, axis=1).mean()),
                          "lvd_velocity": float(vel)})

# ---- beat consistency
def bc(onsets, beats, sigma):
    if len(beats) == 0:
        return 0.0
    d = np.abs(onsets[:, None] - beats[None, :]).min(1)
    return float(np.exp(-d ** 2 / (2 * sigma ** 2)).mean())

for name, seed_env in [("bursts", 0), ("noise", 1)]:
    n_env = 300
    if seed_env == 0:
        env = 0.2 * rng.uniform(size=n_env)
        for p in rng.choice(n_env - 10, size=12, replace=False) + 5:
            env[p:p + 3] += [2.0, 1.0, 0.4]
    else:
        env = rng.gamma(2.0, size=n_env)
    env = r6(env)
    fps = 30.0
    frames = 90
    tt = np.arange(frames) / fps
    pos = np.stack([np.sin(2 * np.pi * f * tt + ph) * a for f, ph, a in
                    [(0.7, 0.1, 10), (1.3, 0.5, 5), (0.4, 1.0, 3), (2.1, 0.2, 2), (0.9, 2.0, 4), (1.7, 0.3, 1)]], 1)
    pos = r6(pos + 0.3 * rng.normal(size=pos.shape))
    onsets = librosa.onset.onset_detect(onset_envelope=env, sr=16000, hop_length=160, units="time")
    jp = pos.reshape(frames, -1, 3)
    speed = np.linalg.norm(jp[1:] - jp[:-1], axis=2).mean(1) * fps
    mins = argrelextrema(speed, np.less, order=7)[0]
    beats = (mins + 0.5) / fps
    cases["beat"].append({"name": name, "env": env.tolist(), "sr": 16000, "hop": 160, "fps": fps,
                          "pos": pos.ravel().tolist(), "dim": 6, "onsets": onsets.tolist(),
                          "speed": speed.tolist(), "minima": mins.tolist(), "beats": beats.tolist(),
                          "sigma": 0.3, "order": 7, "bc": bc(onsets, beats, 0.3)})

# ---- jerk, L1 diversity
for name, p in [("random", rng.normal(size=(25, 9))), ("cubic", (np.arange(20.0)[:, None] ** 3) * [[0.01, -0.02, 0.5, 1, 0, 0]])]:
    p = r6(p)
    fps = 30.0
    j = p.reshape(p.shape[0], -1, 3)
    d3 = j[3:] - 3 * j[2:-1] + 3 * j[1:-2] - j[:-3]
    seqs = [r6(rng.normal(size=(n, p.shape[1]))) for n in (12, 10, 15)]
    m = min(s.shape[0] for s in seqs)
    pair = np.mean([np.abs(seqs[a][:m] - seqs[b][:m]).mean() for a in range(3) for b in range(a + 1, 3)])
    stack = np.concatenate(seqs)
    cases["motion"].append({"name": name, "fps": fps, "dim": p.shape[1], "pos": p.ravel().tolist(),
                            "jerk": float(np.linalg.norm(d3, axis=2).mean() * fps ** 3),
                            "seqs": [s.ravel().tolist() for s in seqs],
                            "l1_pairwise": float(pair),
                            "l1_from_mean": float(np.abs(stack - stack.mean(0)).sum() / stack.shape[0])})

# ---- filtered beat consistency (own generator, so the cases above keep their inputs)
rng2 = np.random.default_rng(20261214)
for name in ["strokes", "noise", "short"]:
    fps = 30.0
    frames = 12 if name == "short" else 150
    tt = np.arange(frames) / fps
    if name == "noise":
        pos = rng2.normal(size=(frames, 9))
    else:
        # strokes: speed drops to rest between bursts, plus jitter
        burst = np.clip(np.sin(2 * np.pi * 0.8 * tt), 0, None) ** 2
        pos = np.stack([np.cumsum(burst) * a + 0.05 * rng2.normal(size=frames) for a in (3, -2, 1, 0.5, 2, -1, 1, 1, -3)], 1)
    pos = r6(pos)
    env = r6(0.2 * rng2.uniform(size=500))
    for p_ in rng2.choice(490, size=14, replace=False) + 5:
        env[p_:p_ + 3] += [2.0, 1.0, 0.4]
    onsets = librosa.onset.onset_detect(onset_envelope=env, sr=16000, hop_length=160, units="time")
    jp = pos.reshape(frames, -1, 3)
    speed = np.linalg.norm(jp[1:] - jp[:-1], axis=2).mean(1) * fps
    smooth = gaussian_filter1d(speed, 5.0, mode="reflect", truncate=4.0)
    ref = float(np.round(speed.mean() * (1.56 if name == "strokes" else 1.3), 6))
    mins = argrelextrema(smooth, np.less, order=7)[0]
    mins = mins[smooth[mins] > 0.1 * ref]
    beats = (mins + 0.5) / fps
    cases["beat_filtered"].append({"name": name, "env": env.tolist(), "fps": fps, "pos": pos.ravel().tolist(), "dim": 9,
                                   "onsets": onsets.tolist(), "smooth": smooth.tolist(), "ref_speed": ref,
                                   "beats": beats.tolist(), "smooth_frames": 5.0, "min_speed_rel": 0.1,
                                   "sigma": 0.1, "order": 7, "bc": bc(onsets, beats, 0.1)})
# the reference speed threshold must drop beats in one case at least
assert any(len(argrelextrema(np.asarray(c["smooth"]), np.less, order=7)[0]) > len(c["beats"]) for c in cases["beat_filtered"])

OUT.parent.mkdir(parents=True, exist_ok=True)
OUT.write_text(json.dumps(cases))
print(f"wrote {OUT} ({OUT.stat().st_size} bytes)", file=sys.stderr)
for c in cases["cca"]:
    print("cca", c["name"], c["cca"], file=sys.stderr)
for c in cases["frechet"]:
    print("fd", c["name"], c["fd"], file=sys.stderr)
