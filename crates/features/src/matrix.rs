//! A dense row-major `frames × dim` feature matrix.

/// Features of one clip: row `t` (`data[t*dim .. (t+1)*dim]`) is frame `t`, at `fps` frames/s.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMatrix {
    pub fps: f64,
    pub frames: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl FeatureMatrix {
    /// A matrix from row-major data. Panics if `data.len() != frames * dim` (a programming
    /// error, never user input).
    pub fn new(fps: f64, frames: usize, dim: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), frames * dim, "FeatureMatrix data length must be frames*dim");
        Self { fps, frames, dim, data }
    }

    /// All-zero matrix.
    pub fn zeros(fps: f64, frames: usize, dim: usize) -> Self {
        Self { fps, frames, dim, data: vec![0.0; frames * dim] }
    }

    /// Frame `t` as a slice of length `dim`.
    pub fn row(&self, t: usize) -> &[f32] {
        &self.data[t * self.dim..(t + 1) * self.dim]
    }

    /// Mutable frame `t`.
    pub fn row_mut(&mut self, t: usize) -> &mut [f32] {
        &mut self.data[t * self.dim..(t + 1) * self.dim]
    }

    /// Column `d` over all frames (copied).
    pub fn column(&self, d: usize) -> Vec<f32> {
        (0..self.frames).map(|t| self.data[t * self.dim + d]).collect()
    }

    /// Duration covered, `frames / fps` seconds.
    pub fn duration_s(&self) -> f64 {
        if self.fps > 0.0 {
            self.frames as f64 / self.fps
        } else {
            0.0
        }
    }
}
