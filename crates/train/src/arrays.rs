//! Named `frames × dim` f32 arrays in one safetensors file (the cache's per-take format).
//!
//! Every array is stored as a 2-D little-endian F32 tensor; string metadata (the feature spec,
//! the take id) sits in the safetensors header. Reading checks dtype and rank and names the file.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::{tensor::TensorView, Dtype, SafeTensors};

use crate::error::{Result, TrainError};

/// A dense row-major matrix: row `t` is `data[t*cols .. (t+1)*cols]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Matrix {
    /// Panics if `data.len() != rows * cols` (a programming error, never user input).
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), rows * cols, "Matrix data length must be rows*cols");
        Self { rows, cols, data }
    }
    pub fn row(&self, t: usize) -> &[f32] {
        &self.data[t * self.cols..(t + 1) * self.cols]
    }
    /// Rows `start..start+len` as one contiguous slice.
    pub fn rows_slice(&self, start: usize, len: usize) -> &[f32] {
        &self.data[start * self.cols..(start + len) * self.cols]
    }
}

/// Serialise `arrays` (name -> matrix) with `metadata` into safetensors bytes.
pub fn to_bytes(arrays: &BTreeMap<String, Matrix>, metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let bytes: Vec<(String, Vec<u8>, [usize; 2])> = arrays
        .iter()
        .map(|(k, m)| {
            let mut b = Vec::with_capacity(m.data.len() * 4);
            for v in &m.data {
                b.extend_from_slice(&v.to_le_bytes());
            }
            (k.clone(), b, [m.rows, m.cols])
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> =
        bytes.iter().map(|(k, b, s)| (k.clone(), TensorView::new(Dtype::F32, s.to_vec(), b).expect("shape matches bytes"))).collect();
    let meta: HashMap<String, String> = metadata.clone().into_iter().collect();
    safetensors::serialize(views, &Some(meta)).expect("serialising f32 matrices cannot fail")
}

/// Write `arrays` atomically to `path`.
pub fn write(path: &Path, arrays: &BTreeMap<String, Matrix>, metadata: &BTreeMap<String, String>) -> Result<()> {
    unigesture_io::write_atomic(path, &to_bytes(arrays, metadata))?;
    Ok(())
}

/// A parsed array file: the matrices and the header metadata.
#[derive(Debug, Clone)]
pub struct ArrayFile {
    pub arrays: BTreeMap<String, Matrix>,
    pub metadata: BTreeMap<String, String>,
}

impl ArrayFile {
    /// The matrix `name` with `cols` columns, or an error naming the file.
    pub fn take(&mut self, path: &Path, name: &str, cols: usize) -> Result<Matrix> {
        let m = self
            .arrays
            .remove(name)
            .ok_or_else(|| TrainError::Arrays { path: path.into(), reason: format!("no tensor named {name:?}") })?;
        if m.cols != cols {
            return Err(TrainError::Arrays {
                path: path.into(),
                reason: format!("tensor {name:?} has {} columns, expected {cols}", m.cols),
            });
        }
        Ok(m)
    }
}

/// Parse safetensors bytes (`path` only names the source in errors).
pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<ArrayFile> {
    let bad = |reason: String| TrainError::Arrays { path: path.into(), reason };
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let metadata: BTreeMap<String, String> = header.metadata().clone().unwrap_or_default().into_iter().collect();
    let st = SafeTensors::deserialize(bytes).map_err(|source| TrainError::SafeTensors {
        path: path.into(),
        what: "not a safetensors file",
        source,
    })?;
    let mut arrays = BTreeMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(format!("tensor {name:?} is {:?}, expected F32", view.dtype())));
        }
        let shape = view.shape();
        let (rows, cols) = match shape {
            [r, c] => (*r, *c),
            _ => return Err(bad(format!("tensor {name:?} has shape {shape:?}, expected 2-D"))),
        };
        let data: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        arrays.insert(name, Matrix::new(rows, cols, data));
    }
    Ok(ArrayFile { arrays, metadata })
}

/// Read and parse the array file at `path`.
pub fn read(path: &Path) -> Result<ArrayFile> {
    let bytes = unigesture_io::read(path)?;
    from_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.safetensors");
        let mut arrays = BTreeMap::new();
        arrays.insert("body".to_string(), Matrix::new(2, 3, vec![1., 2., 3., 4., 5., -6.5]));
        let mut meta = BTreeMap::new();
        meta.insert("spec".to_string(), "mel".to_string());
        write(&p, &arrays, &meta).unwrap();
        let mut f = read(&p).unwrap();
        assert_eq!(f.metadata["spec"], "mel");
        let e = f.clone().take(&p, "body", 4).unwrap_err().to_string();
        assert!(e.contains("3 columns") && e.contains("a.safetensors"), "{e}");
        assert_eq!(f.take(&p, "body", 3).unwrap(), arrays["body"]);
        std::fs::write(&p, b"garbage").unwrap();
        assert!(read(&p).unwrap_err().to_string().contains("not a safetensors file"));
    }
}
