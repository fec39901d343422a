#!/usr/bin/env python3
"""Realistic speech with exact phone timings, for `unigesture synth --speech`.

Usage: speech_corpus.py OUT [--minutes M] [--seed S] [--jobs J]
  Writes OUT/{speaker id}/{name}.wav (16 kHz mono 16-bit) with OUT/{speaker id}/{name}.TextGrid
  (`words` and `phones` tiers, ARPAbet, pauses empty) for speaker ids 1..30, about M minutes in
  all (default 180), and OUT/MANIFEST.tsv (one row per recording: voice, variant, augmentation).
  Run through scripts/speech_corpus.sh, which checks the pinned sources and installs the aligner.

Voices (the 30 speakers): the seven English voices of Debian's flite (kal16, awb, rms, slt) and
festival (kal_diphone, ked_diphone, cmu_us_slt_arctic_hts), each as several speakers: speaker k
is voice (k-1) mod 7 with its own tempo (duration stretch 0.85-1.2), pitch target (flite's
int_f0_target_mean) and vocal-tract scale (the waveform resampled by 0.88-1.14, which moves f0
and the formants together, as between people of other sizes), drawn from (seed, k).

Text: sentences of Debian's `fortunes` (quotations, riddles, literature: statements, questions,
exclamations), kept when every word is in the aligner's dictionary and the line holds no digits;
each recording reads 25-40 s of them with pauses of 0.2-1.2 s between sentences.

Labels: every sentence is aligned on its own, after the voice's resampling and before any
augmentation, by pocketsphinx 5.1.1 (scripts/align_phones.py's `align`), so every voice shares
one phone set and one aligner; a sentence the aligner cannot align is reported and left out.

Augmentation (after alignment, so timings stay exact; per recording, drawn from (seed, speaker, name)):
room reverb (exponentially decaying noise, RT60 0.15-0.9 s, 60 % of recordings), microphone EQ
(high-pass 50-300 Hz, low-pass 3.4-8 kHz, a spectral tilt of +-3 dB/octave), background noise
(white, pink or brown, SNR 8-40 dB, 80 %), level (peak -1 to -24 dBFS).

Deterministic: the same sources, seed and minutes give the same files.
"""
import argparse
import os
import random
import re
import subprocess
import sys
import tempfile
import wave
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from align_phones import align, intervals, textgrid  # noqa: E402

SR = 16000
SPEAKERS = 30
VOICES = [("flite", "kal16"), ("flite", "awb"), ("flite", "rms"), ("flite", "slt"),
          ("festival", "kal_diphone"), ("festival", "ked_diphone"), ("festival", "cmu_us_slt_arctic_hts")]
# flite's voices' own f0 means (Hz), about which the speakers' pitch targets are drawn
F0 = {"kal16": 105, "awb": 110, "rms": 100, "slt": 180}
FORTUNES = Path("/usr/share/games/fortunes")
TEXT_FILES = ["fortunes", "literature", "wisdom", "people", "riddles", "education", "science",
              "humorists", "platitudes", "work", "food", "pets", "love", "kids", "men-women",
              "politics", "sports", "miscellaneous", "magic", "medicine", "news", "paradoxum", "songs-poems"]


def variant(k, seed):
    """Speaker k's voice and variant (module doc)."""
    rnd = random.Random(f"speaker:{seed}:{k}")
    engine, voice = VOICES[(k - 1) % len(VOICES)]
    v = {"speaker": k, "engine": engine, "voice": voice,
         "stretch": round(rnd.uniform(0.85, 1.2), 3),
         "scale": round(rnd.uniform(0.88, 1.14), 3)}
    # the first speaker of each voice keeps the voice's own tract
    if k <= len(VOICES):
        v["scale"] = 1.0
    if engine == "flite":
        v["f0"] = round(F0[voice] * rnd.uniform(0.85, 1.2))
    return v


def sentences(decoder):
    """Fortunes split into sentences whose words the aligner knows: (text for the voice, words)."""
    out = []
    for name in TEXT_FILES:
        raw = (FORTUNES / name).read_text(encoding="latin-1")
        for entry in raw.split("\n%\n"):
            # attributions and quoted dialogue markers off; one line
            body = " ".join(l.strip() for l in entry.splitlines() if l.strip() and not l.strip().startswith("--"))
            for s in re.findall(r"[^.!?]+[.!?]+", body):
                s = s.strip().strip('"').strip()
                if re.search(r"[0-9@#$%&*/\\<>=_|~^{}\[\]]", s) or not re.match(r"^[A-Za-z]", s):
                    continue
                words = re.findall(r"[A-Za-z']+", s)
                words = [w.strip("'").lower() for w in words if w.strip("'")]
                if not 4 <= len(words) <= 30:
                    continue
                if all(decoder.lookup_word(w) is not None for w in words):
                    out.append((s, words))
    # one order for every run; duplicates (the same quotation in two files) once
    seen, uniq = set(), []
    for s, w in out:
        key = " ".join(w)
        if key not in seen:
            seen.add(key)
            uniq.append((s, w))
    return uniq


def read_wav(path):
    with wave.open(str(path)) as w:
        if w.getsampwidth() != 2:
            raise RuntimeError(f"{path}: not 16-bit")
        x = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float64) / 32768.0
        if w.getnchannels() > 1:
            x = x.reshape(-1, w.getnchannels()).mean(axis=1)
        return x, w.getframerate()


def resample(x, n_out):
    """Band-limited resampling to n_out samples (the spectrum cut or padded)."""
    n = len(x)
    if n_out == n:
        return x
    X = np.fft.rfft(x)
    m = n_out // 2 + 1
    Y = np.zeros(m, dtype=complex)
    k = min(m, len(X))
    Y[:k] = X[:k]
    return np.fft.irfft(Y, n_out) * (n_out / n)


def render(v, text, tmp):
    """The sentence in voice v, at 16 kHz after the speaker's tract scale."""
    wav = Path(tmp) / "s.wav"
    if v["engine"] == "flite":
        cmd = ["flite", "-voice", v["voice"], "--setf", f"duration_stretch={v['stretch']}",
               "--setf", f"int_f0_target_mean={v['f0']}", "-t", text, "-o", str(wav)]
    else:
        txt = Path(tmp) / "s.txt"
        txt.write_text(text + "\n")
        cmd = ["text2wave", "-eval", f"(voice_{v['voice']})", "-eval",
               f"(Parameter.set 'Duration_Stretch {v['stretch']})", "-o", str(wav), str(txt)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    x, sr = read_wav(wav)
    # played at scale × its rate and resampled to 16 kHz: pitch and formants × scale
    return resample(x, int(round(len(x) * SR / (sr * v["scale"]))))


def fft_conv(x, h):
    n = len(x) + len(h) - 1
    size = 1 << (n - 1).bit_length()
    return np.fft.irfft(np.fft.rfft(x, size) * np.fft.rfft(h, size), size)[:len(x)]


def augment(x, rnd):
    """Room, microphone, noise and level (module doc); returns the signal and what was done."""
    npr = np.random.default_rng(rnd.getrandbits(64))
    did = []
    if rnd.random() < 0.6:
        rt60 = rnd.uniform(0.15, 0.9)
        t = np.arange(int(rt60 * SR)) / SR
        h = npr.standard_normal(len(t)) * np.exp(-6.9 * t / rt60)
        h[: int(0.004 * SR)] = 0
        wet = fft_conv(x, h)
        wet *= np.sqrt(np.sum(x ** 2) / max(np.sum(wet ** 2), 1e-12))
        mix = rnd.uniform(0.15, 0.6)
        x = (1 - mix) * x + mix * wet
        did.append(f"reverb rt60={rt60:.2f} mix={mix:.2f}")
    hp, lp, tilt = rnd.uniform(50, 300), rnd.uniform(3400, 8000), rnd.uniform(-3, 3)
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(len(x), 1 / SR)
    g = 1 / np.sqrt(1 + (hp / np.maximum(f, 1)) ** 4) / np.sqrt(1 + (f / lp) ** 8)
    g *= 10 ** (tilt * np.log2(np.maximum(f, 50) / 1000) / 20)
    x = np.fft.irfft(X * g, len(x))
    did.append(f"eq hp={hp:.0f} lp={lp:.0f} tilt={tilt:+.1f}")
    if rnd.random() < 0.8:
        kind = rnd.choice(["white", "pink", "brown"])
        w = npr.standard_normal(len(x))
        if kind != "white":
            W = np.fft.rfft(w)
            fw = np.fft.rfftfreq(len(w), 1 / SR)
            W /= np.maximum(fw, 20) ** (0.5 if kind == "pink" else 1.0)
            w = np.fft.irfft(W, len(w))
        snr = rnd.uniform(8, 40)
        # speech power over its active part (above -40 dB of the peak frame)
        frames = x[: len(x) // 160 * 160].reshape(-1, 160)
        p = np.mean(frames ** 2, axis=1)
        ps = np.mean(p[p > p.max() * 1e-4])
        x = x + w * np.sqrt(ps / (np.mean(w ** 2) * 10 ** (snr / 10)))
        did.append(f"noise {kind} snr={snr:.0f}")
    peak = rnd.uniform(-24, -1)
    x = x / max(np.max(np.abs(x)), 1e-9) * 10 ** (peak / 20)
    did.append(f"peak {peak:.0f} dBFS")
    return x, did


def write_wav(path, x):
    pcm = np.clip(np.round(x * 32767), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(SR)
        w.writeframes(pcm.tobytes())


def recording(job):
    """One recording: sentences in the speaker's voice, aligned one by one, joined, augmented."""
    v, name, texts, seed, out = job
    from pocketsphinx import Decoder
    decoder = Decoder(samprate=SR, bestpath=False, loglevel="FATAL")
    frate = int(decoder.config["frate"])
    rnd = random.Random(f"recording:{seed}:{v['speaker']}:{name}")
    pieces, words_iv, phones_iv, skipped = [], [], [], []
    t0 = 0.0

    def silence(s):
        return np.zeros(int(round(s * SR)))

    lead = silence(rnd.uniform(0.2, 0.7))
    pieces.append(lead)
    t0 += len(lead) / SR
    with tempfile.TemporaryDirectory() as tmp:
        for text, words in texts:
            x = render(v, text, tmp)
            raw = np.clip(np.round(x * 32767 / max(np.max(np.abs(x)), 1e-9) * 0.5), -32768, 32767).astype("<i2").tobytes()
            try:
                al = align(decoder, raw, " ".join(words))
            except RuntimeError as e:
                skipped.append(f"{text!r}: the aligner failed ({e})")
                continue
            if al is None:
                skipped.append(f"{text!r}: the aligner returned no alignment")
                continue
            n = len(x)
            dur = n / SR
            t = lambda fr: t0 + min(fr / frate, dur)
            wiv, piv = intervals(al, t)
            if not any(w for _, _, w in wiv):
                skipped.append(f"{text!r}: the alignment holds no word")
                continue
            words_iv += wiv
            phones_iv += piv
            pieces.append(x)
            t0 += dur
            gap = silence(rnd.uniform(0.2, 1.2))
            pieces.append(gap)
            t0 += len(gap) / SR
    if len(pieces) < 3:
        return name, v, 0.0, [], skipped
    x = np.concatenate(pieces)
    x, did = augment(x, rnd)
    xmax = len(x) / SR

    def tier(iv):
        # gaps between sentences become empty intervals; times on a 1 ms grid, contiguous
        out, at = [], 0.0
        for a, b, text in iv:
            a, b = round(a, 3), round(b, 3)
            if a > at:
                out.append((at, a, ""))
            if b > a:
                out.append((a, b, text))
                at = b
        if at < round(xmax, 3):
            out.append((at, round(xmax, 3), ""))
        # neighbouring empty intervals merged
        merged = []
        for a, b, text in out:
            if merged and text == "" and merged[-1][2] == "":
                merged[-1] = (merged[-1][0], b, "")
            else:
                merged.append((a, b, text))
        return merged

    spk_dir = Path(out) / str(v["speaker"])
    spk_dir.mkdir(parents=True, exist_ok=True)
    write_wav(spk_dir / f"{name}.wav", x)
    (spk_dir / f"{name}.TextGrid").write_text(
        textgrid(round(xmax, 3), [("words", tier(words_iv)), ("phones", tier(phones_iv))]))
    return name, v, xmax, did, skipped


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--minutes", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    a = ap.parse_args()
    from pocketsphinx import Decoder
    pool_text = sentences(Decoder(samprate=SR, bestpath=False, loglevel="FATAL"))
    print(f"{len(pool_text)} sentences of fortunes the aligner's dictionary covers", file=sys.stderr)
    rnd = random.Random(f"text:{a.seed}")
    order = list(range(len(pool_text)))
    rnd.shuffle(order)
    # recordings of 25-40 s; sentences read at about 2.6 words a second
    per_rec = 32.0
    n_rec = max(SPEAKERS, int(round(a.minutes * 60 / per_rec)))
    jobs, cursor = [], 0
    for r in range(n_rec):
        k = r % SPEAKERS + 1
        v = variant(k, a.seed)
        target = rnd.uniform(25, 40) / v["stretch"]
        texts, seconds = [], 0.0
        while seconds < target:
            s = pool_text[order[cursor % len(order)]]
            cursor += 1
            texts.append(s)
            seconds += len(s[1]) / 2.6 + 0.6
        jobs.append((v, f"r{r // SPEAKERS + 1:03d}", texts, a.seed, str(a.out)))
    a.out.mkdir(parents=True, exist_ok=True)
    rows, total, skipped_all = [], 0.0, 0
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for name, v, secs, did, skipped in ex.map(recording, jobs):
            for s in skipped:
                print(f"speaker {v['speaker']} {name}: skipped {s}", file=sys.stderr)
            skipped_all += len(skipped)
            if secs == 0:
                print(f"speaker {v['speaker']} {name}: no sentence aligned: no recording", file=sys.stderr)
                continue
            total += secs
            rows.append("\t".join([str(v["speaker"]), name, f"{secs:.2f}", v["engine"], v["voice"],
                                   f"stretch={v['stretch']} scale={v['scale']}" + (f" f0={v['f0']}" if "f0" in v else ""),
                                   "; ".join(did)]))
            print(f"speaker {v['speaker']:2} {name} {secs:5.1f} s  ({total / 60:.1f} min)", file=sys.stderr)
    rows.sort(key=lambda r: (int(r.split("\t")[0]), r.split("\t")[1]))
    (a.out / "MANIFEST.tsv").write_text("speaker\tname\tseconds\tengine\tvoice\tvariant\taugmentation\n" + "\n".join(rows) + "\n")
    print(f"{len(rows)} recordings, {total / 60:.1f} min, {skipped_all} sentences skipped", file=sys.stderr)


if __name__ == "__main__":
    main()
