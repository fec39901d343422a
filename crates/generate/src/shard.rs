//! `--shard i/n`: split a list of inputs across `n` machines or array jobs.
//!
//! Shard `i` (0-based, `0 ≤ i < n`) takes items `i, i+n, i+2n, …` of the list in the order
//! given, so the `n` shards are disjoint, cover the list, and differ in size by at most one.
//! With a Slurm array: `--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`.

use crate::GenerateError;

/// A parsed `i/n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = GenerateError;
    fn from_str(s: &str) -> Result<Self, GenerateError> {
        let bad = |why: &str| GenerateError::Option(format!("--shard {s:?}: {why} (expected i/n with 0 ≤ i < n, e.g. 0/4)"));
        let (a, b) = s.split_once('/').ok_or_else(|| bad("no '/'"))?;
        let index: usize = a.trim().parse().map_err(|_| bad("i is not a whole number"))?;
        let count: usize = b.trim().parse().map_err(|_| bad("n is not a whole number"))?;
        if count == 0 {
            return Err(bad("n must be at least 1"));
        }
        if index >= count {
            return Err(bad("i must be smaller than n"));
        }
        Ok(Shard { index, count })
    }
}

impl Shard {
    /// This shard's items of `items` (every `count`-th, starting at `index`).
    pub fn select<T: Clone>(&self, items: &[T]) -> Vec<T> {
        items.iter().skip(self.index).step_by(self.count).cloned().collect()
    }
}
