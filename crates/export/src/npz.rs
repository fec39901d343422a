//! NumPy `.npz` (a zip of `.npy` files) writer and reader.
//!
//! `.npy` version 1.0: the magic `\x93NUMPY`, version bytes `1 0`, a little-endian u16 header
//! length, then an ASCII dict `{'descr': ..., 'fortran_order': False, 'shape': (...), }` padded
//! with spaces and a final `\n` so that the data starts at a multiple of 64 bytes, then the
//! C-order data. Supported dtypes: `<f4`, `<i4` and `<U{n}` (UTF-32LE strings, which
//! `np.load(..., allow_pickle=False)` reads). The members are stored uncompressed, as
//! `np.savez` does. The format is small enough that a crate (`ndarray-npy`) would bring
//! `ndarray` for nothing; the tests read the files back with NumPy itself.

use std::collections::BTreeMap;
use std::io::{Cursor, Read, Write};
use std::path::Path;

use crate::ExportError;

/// Why bytes are not a `.npy` array this module reads ([`NpyArray::from_npy`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct NpyError(pub String);

/// The element data of one array.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    F32(Vec<f32>),
    I32(Vec<i32>),
    /// Fixed-width unicode strings (`<U{n}`, n = the longest string in characters).
    Str(Vec<String>),
}

/// An n-dimensional array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl NpyArray {
    pub fn f32(shape: &[usize], data: Vec<f32>) -> Self {
        Self { shape: shape.to_vec(), data: NpyData::F32(data) }
    }
    pub fn i32(shape: &[usize], data: Vec<i32>) -> Self {
        Self { shape: shape.to_vec(), data: NpyData::I32(data) }
    }
    pub fn strings(data: Vec<String>) -> Self {
        Self { shape: vec![data.len()], data: NpyData::Str(data) }
    }

    fn len(&self) -> usize {
        match &self.data {
            NpyData::F32(v) => v.len(),
            NpyData::I32(v) => v.len(),
            NpyData::Str(v) => v.len(),
        }
    }

    /// The `.npy` file bytes. Fails when the shape does not match the element count.
    pub fn to_npy(&self, name: &str) -> Result<Vec<u8>, ExportError> {
        let count: usize = self.shape.iter().product();
        if count != self.len() {
            return Err(ExportError::invalid(
                format!("npz array '{name}'"),
                format!("shape {:?} holds {count} elements but {} were given", self.shape, self.len()),
            ));
        }
        let (descr, body): (String, Vec<u8>) = match &self.data {
            NpyData::F32(v) => ("<f4".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            NpyData::I32(v) => ("<i4".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            NpyData::Str(v) => {
                let width = v.iter().map(|s| s.chars().count()).max().unwrap_or(0).max(1);
                let mut b = Vec::with_capacity(v.len() * width * 4);
                for s in v {
                    let n = s.chars().count();
                    b.extend(s.chars().flat_map(|c| (c as u32).to_le_bytes()));
                    b.extend(std::iter::repeat_n(0u8, (width - n) * 4));
                }
                (format!("<U{width}"), b)
            }
        };
        let shape = match self.shape.len() {
            0 => "()".to_string(),
            1 => format!("({},)", self.shape[0]),
            _ => format!("({})", self.shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
        };
        let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        let unpadded = 10 + header.len() + 1;
        header.extend(std::iter::repeat_n(' ', (64 - unpadded % 64) % 64));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + body.len());
        out.extend(b"\x93NUMPY\x01\x00");
        out.extend((header.len() as u16).to_le_bytes());
        out.extend(header.as_bytes());
        out.extend(body);
        Ok(out)
    }

    /// Parse `.npy` bytes (the dtypes this module writes; C order only).
    pub fn from_npy(bytes: &[u8]) -> Result<Self, NpyError> {
        Self::parse_npy(bytes).map_err(NpyError)
    }

    fn parse_npy(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            return Err("not a .npy file (bad magic)".into());
        }
        let (hlen, start) = match bytes[6] {
            1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
            2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, 12),
            v => return Err(format!("unsupported .npy version {v}")),
        };
        let header = bytes.get(start..start + hlen).ok_or("header runs past the end of the file")?;
        let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
        let field = |key: &str| -> Result<&str, String> {
            let i = header.find(&format!("'{key}':")).ok_or(format!("header has no '{key}'"))?;
            Ok(header[i + key.len() + 3..].trim_start())
        };
        let descr = field("descr")?;
        let descr = descr.strip_prefix('\'').and_then(|d| d.split('\'').next()).ok_or("bad descr")?;
        if field("fortran_order")?.starts_with("True") {
            return Err("Fortran-order arrays are not supported".into());
        }
        let shape_s = field("shape")?;
        let shape_s = shape_s.strip_prefix('(').and_then(|s| s.split(')').next()).ok_or("bad shape")?;
        let shape = shape_s
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape entry '{s}'")))
            .collect::<Result<Vec<_>, _>>()?;
        let count: usize = shape.iter().product();
        let body = &bytes[start + hlen..];
        let need = |w: usize| -> Result<&[u8], String> {
            body.get(..count * w).ok_or(format!("{} data bytes for shape {shape:?} of {descr}, need {}", body.len(), count * w))
        };
        let data = match descr {
            "<f4" => NpyData::F32(need(4)?.chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()),
            "<i4" => NpyData::I32(need(4)?.chunks(4).map(|c| i32::from_le_bytes(c.try_into().unwrap())).collect()),
            d if d.starts_with("<U") => {
                let w: usize = d[2..].parse().map_err(|_| format!("bad dtype {d}"))?;
                let strs = need(4 * w)?
                    .chunks(4 * w.max(1))
                    .map(|c| {
                        c.chunks(4)
                            .map(|u| u32::from_le_bytes(u.try_into().unwrap()))
                            .take_while(|&u| u != 0)
                            .map(|u| char::from_u32(u).ok_or("invalid character in a string"))
                            .collect::<Result<String, _>>()
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                NpyData::Str(if w == 0 { vec![String::new(); count] } else { strs })
            }
            d => return Err(format!("unsupported dtype {d}")),
        };
        Ok(Self { shape, data })
    }
}

/// The `.npz` bytes of named arrays (member `name.npy` each, stored uncompressed).
pub fn npz_bytes(arrays: &[(String, NpyArray)]) -> Result<Vec<u8>, ExportError> {
    let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
    // fixed timestamp: identical input gives identical bytes
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default())
        .large_file(arrays.iter().any(|(_, a)| a.len() * 4 > u32::MAX as usize / 2));
    let zerr = |e: zip::result::ZipError| ExportError::encode("npz", e);
    for (name, a) in arrays {
        let npy = a.to_npy(name)?;
        zip.start_file(format!("{name}.npy"), opts).map_err(zerr)?;
        zip.write_all(&npy).map_err(|e| ExportError::encode("npz", e))?;
    }
    Ok(zip.finish().map_err(zerr)?.into_inner())
}

/// Read an `.npz` file into its arrays (keys without `.npy`).
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>, ExportError> {
    let bytes = unigesture_io::read(path)?;
    let ferr = |problem: String| ExportError::Format { path: path.to_path_buf(), problem };
    let archive =
        |what: String, e: Box<dyn std::error::Error + Send + Sync>| ExportError::Archive { path: path.to_path_buf(), what, source: e };
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(|e| archive("not a zip archive".into(), e.into()))?;
    let mut out = BTreeMap::new();
    for i in 0..zip.len() {
        let mut f = zip.by_index(i).map_err(|e| archive(format!("member {i}"), e.into()))?;
        let name = f.name().to_string();
        let key = name.strip_suffix(".npy").ok_or_else(|| ferr(format!("member '{name}' is not a .npy file")))?.to_string();
        let mut buf = Vec::new();
        f.read_to_end(&mut buf).map_err(|e| archive(name.clone(), e.into()))?;
        let a = NpyArray::from_npy(&buf).map_err(|e| archive(name.clone(), e.into()))?;
        out.insert(key, a);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_64_aligned_and_roundtrips() {
        for a in [
            NpyArray::f32(&[2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.5]),
            NpyArray::f32(&[], vec![30.0]),
            NpyArray::i32(&[3], vec![-1, 0, 1]),
            NpyArray::strings(vec!["Hips".into(), "LeftArm".into(), "ü".into()]),
        ] {
            let b = a.to_npy("x").unwrap();
            let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
            assert_eq!((10 + hl) % 64, 0);
            assert_eq!(b[10 + hl - 1], b'\n');
            assert_eq!(NpyArray::from_npy(&b).unwrap(), a);
        }
    }

    #[test]
    fn shape_mismatch_is_an_error() {
        let e = NpyArray::f32(&[2, 2], vec![1.0]).to_npy("positions").unwrap_err().to_string();
        assert!(e.contains("positions") && e.contains("4 elements"), "{e}");
    }

    #[test]
    fn npz_roundtrip_and_bad_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npz");
        let arrays = vec![("a".to_string(), NpyArray::f32(&[2], vec![1.0, 2.0])), ("b".to_string(), NpyArray::i32(&[1, 1], vec![7]))];
        unigesture_io::write_atomic(&p, &npz_bytes(&arrays).unwrap()).unwrap();
        let back = read_npz(&p).unwrap();
        assert_eq!(back["a"], arrays[0].1);
        assert_eq!(back["b"], arrays[1].1);
        assert_eq!(npz_bytes(&arrays).unwrap(), npz_bytes(&arrays).unwrap(), "deterministic");
        let bad = dir.path().join("bad.npz");
        std::fs::write(&bad, b"hello").unwrap();
        let e = read_npz(&bad).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("bad.npz") && msg.contains("not a zip archive"), "{msg}");
        let source = std::error::Error::source(&e).expect("the zip error is kept");
        assert!(source.downcast_ref::<zip::result::ZipError>().is_some(), "{source:?}");
    }
}
