#!/usr/bin/env python3
"""Phone-level forced alignment of recordings with known transcripts, written as Praat TextGrids.

Usage: align_phones.py TRANSCRIPTION WAV_DIR OUT_DIR
  TRANSCRIPTION: CMU Sphinx transcript lines, `<s> words ... </s> (utterance id)`; the audio of
  each line is WAV_DIR/<utterance id>.wav (16 kHz mono 16-bit, as pocketsphinx's test data).
  OUT_DIR/<utterance id>.TextGrid gets a `words` and a `phones` interval tier (BEAT's layout:
  pauses are empty intervals; phones are CMUdict ARPAbet without stress digits).

The aligner is pocketsphinx 5.1.1's (its bundled en-us acoustic model and dictionary): a first
pass to set up the utterance, `set_alignment()`, a second pass, `get_alignment()`; 10 ms
frames. An utterance it cannot align, or with a word missing from its dictionary, is reported on
stderr and skipped (no TextGrid is written for it); the script exits 1 if any was skipped.
Run through scripts/align_testdata.sh, which installs the pinned aligner.
"""
import re
import sys
import wave
from pathlib import Path

from pocketsphinx import Decoder


def textgrid(xmax, tiers):
    out = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "",
           "xmin = 0 ", f"xmax = {xmax} ", "tiers? <exists> ", f"size = {len(tiers)} ", "item []: "]
    for k, (name, iv) in enumerate(tiers, 1):
        out += [f"    item [{k}]:", '        class = "IntervalTier" ', f'        name = "{name}" ',
                "        xmin = 0 ", f"        xmax = {xmax} ", f"        intervals: size = {len(iv)} "]
        for j, (a, b, text) in enumerate(iv, 1):
            out += [f"        intervals [{j}]:", f"            xmin = {a} ", f"            xmax = {b} ",
                    f'            text = "{text}" ']
    return "\n".join(out) + "\n"


def align(decoder, raw, words):
    decoder.set_align_text(words)
    decoder.start_utt()
    decoder.process_raw(raw, full_utt=True)
    decoder.end_utt()
    decoder.set_alignment()
    decoder.start_utt()
    decoder.process_raw(raw, full_utt=True)
    decoder.end_utt()
    return decoder.get_alignment()


def intervals(alignment, t):
    """The alignment's words and phones as (start, end, label), times `t(frame)`; pauses and
    fillers are empty labels, alternative pronunciations' "(2)" suffixes dropped."""
    word_iv, phone_iv = [], []
    for wd in alignment:
        name = re.sub(r"\(\d+\)$", "", wd.name)
        word_iv.append((t(wd.start), t(wd.start + wd.duration), "" if name.startswith(("<", "[")) else name))
        for p in wd:
            phone_iv.append((t(p.start), t(p.start + p.duration), "" if p.name in ("SIL", "+NSN+", "+SPN+") else p.name))
    return word_iv, phone_iv


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    transcription, wav_dir, out_dir = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    out_dir.mkdir(parents=True, exist_ok=True)
    decoder = Decoder(samprate=16000, bestpath=False, loglevel="FATAL")
    frate = int(decoder.config["frate"])
    skipped = 0
    for line in open(transcription, encoding="utf-8"):
        m = re.match(r"\s*(?:<s>)?(.*?)(?:</s>)?\s*\(([^)]+)\)\s*$", line)
        if not m:
            continue
        words, utt = m.group(1).split(), m.group(2)
        wav_path = wav_dir / f"{utt}.wav"
        with wave.open(str(wav_path)) as w:
            if (w.getframerate(), w.getnchannels(), w.getsampwidth()) != (16000, 1, 2):
                print(f"{wav_path}: not 16 kHz mono 16-bit: skipped", file=sys.stderr)
                skipped += 1
                continue
            raw, n = w.readframes(w.getnframes()), w.getnframes()
        missing = [wd for wd in words if decoder.lookup_word(wd) is None]
        if missing:
            print(f"{wav_path}: words not in the aligner's dictionary: {' '.join(missing)}: skipped", file=sys.stderr)
            skipped += 1
            continue
        try:
            alignment = align(decoder, raw, " ".join(words))
        except RuntimeError as e:
            print(f"{wav_path}: the aligner failed ({e}): skipped", file=sys.stderr)
            skipped += 1
            continue
        xmax = round(n / 16000, 3)
        t = lambda f: min(round(f / frate, 3), xmax)
        word_iv, phone_iv = intervals(alignment, t)
        for iv in (word_iv, phone_iv):
            if iv and iv[-1][1] < xmax:
                iv.append((iv[-1][1], xmax, ""))
        if not any(text for _, _, text in phone_iv):
            print(f"{wav_path}: the alignment holds no phone: skipped", file=sys.stderr)
            skipped += 1
            continue
        (out_dir / f"{utt}.TextGrid").write_text(textgrid(xmax, [("words", word_iv), ("phones", phone_iv)]))
        print(f"{utt}: {len(word_iv)} words, {len(phone_iv)} phones, {xmax} s")
    sys.exit(1 if skipped else 0)


if __name__ == "__main__":
    main()
