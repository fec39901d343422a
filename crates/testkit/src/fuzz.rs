//! Seeded mutations of a valid file, for the tests that hold a parser to "an error naming the
//! file, or a result; never a panic": truncations, bit flips, bytes overwritten, inserted or
//! deleted, a line repeated or dropped, and numbers replaced by huge, negative or non-finite
//! ones. [`cases`] runs a fixed number in CI (seconds) and more under `UNIGESTURE_FUZZ_CASES=N`.
//!
//! Written by hand (a xorshift generator): the mutations are those of text and binary formats
//! alike, and a test's cases must be the same on every run; `proptest`'s shrinking adds nothing
//! to a check whose only failure is a panic, which names the case.

/// How many mutated cases a fuzz test runs: `default`, or `UNIGESTURE_FUZZ_CASES`.
pub fn cases(default: usize) -> usize {
    std::env::var("UNIGESTURE_FUZZ_CASES").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(default)
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

const NUMBERS: [&str; 8] = ["1e309", "-1e309", "NaN", "inf", "-1", "0", "18446744073709551616", "4000000000"];

/// `n` mutations of `valid`, each with a description of what was done (for the failure message).
pub fn mutations(valid: &[u8], seed: u64, n: usize) -> Vec<(String, Vec<u8>)> {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let mut b = valid.to_vec();
        let len = b.len().max(1);
        let what = match rng.below(7) {
            0 => {
                let at = rng.below(len);
                b.truncate(at);
                format!("truncated at {at}")
            }
            1 => {
                let k = 1 + rng.below(8);
                for _ in 0..k {
                    if !b.is_empty() {
                        let i = rng.below(b.len());
                        b[i] ^= 1 << rng.below(8);
                    }
                }
                format!("{k} bit flips")
            }
            2 => {
                let at = rng.below(len);
                let junk: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                let k = junk.len();
                b.splice(at.min(b.len())..at.min(b.len()), junk);
                format!("{k} bytes inserted at {at}")
            }
            3 => {
                let at = rng.below(len).min(b.len());
                let end = (at + 1 + rng.below(64)).min(b.len());
                b.drain(at..end);
                format!("bytes {at}..{end} deleted")
            }
            4 => {
                // a line repeated many times, or dropped
                let lines: Vec<&[u8]> = valid.split(|&c| c == b'\n').collect();
                let k = rng.below(lines.len());
                let times = if rng.below(2) == 0 { 0 } else { 1 + rng.below(1000) };
                let mut v = Vec::new();
                for (i, l) in lines.iter().enumerate() {
                    for _ in 0..if i == k { times } else { 1 } {
                        v.extend_from_slice(l);
                        v.push(b'\n');
                    }
                }
                b = v;
                format!("line {k} written {times} times")
            }
            _ => {
                // a number replaced
                let starts: Vec<usize> =
                    (0..valid.len()).filter(|&i| valid[i].is_ascii_digit() && (i == 0 || !valid[i - 1].is_ascii_alphanumeric())).collect();
                if starts.is_empty() {
                    b.truncate(rng.below(len));
                    "truncated (no number to replace)".to_string()
                } else {
                    let s = starts[rng.below(starts.len())];
                    let e = (s..valid.len()).find(|&i| !(valid[i].is_ascii_digit() || valid[i] == b'.')).unwrap_or(valid.len());
                    let num = NUMBERS[rng.below(NUMBERS.len())];
                    b.splice(s..e, num.bytes());
                    format!("number at {s} replaced by {num}")
                }
            }
        };
        out.push((what, b));
    }
    out
}

/// Runs `parse` on every mutation of `valid` and panics, naming the case, if one panicked.
/// `parse` returns whether it accepted the input (for the caller's own checks, e.g. that an
/// error names the file).
pub fn never_panics(valid: &[u8], seed: u64, n: usize, mut parse: impl FnMut(&[u8]) -> bool) -> (usize, usize) {
    let (mut accepted, mut refused) = (0, 0);
    for (what, bytes) in mutations(valid, seed, n) {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&bytes))) {
            Ok(true) => accepted += 1,
            Ok(false) => refused += 1,
            Err(_) => panic!("the parser panicked on the valid input with {what}"),
        }
    }
    (accepted, refused)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_are_seeded_and_vary() {
        let valid = b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0.0 1.5 2\n}\nFrames: 3\n";
        let a = mutations(valid, 1, 60);
        assert_eq!(a, mutations(valid, 1, 60));
        assert_ne!(a, mutations(valid, 2, 60));
        assert!(a.iter().filter(|(_, b)| b != valid).count() > 40);
        let kinds: std::collections::BTreeSet<&str> = a.iter().map(|(w, _)| w.split(' ').next().unwrap()).collect();
        assert!(kinds.len() >= 5, "{kinds:?}");
        let (ok, bad) = never_panics(valid, 1, 60, |b| b.starts_with(b"HIER"));
        assert_eq!(ok + bad, 60);
    }
}
