//! Index a BEAT folder: find every take (recursively), pair its parts, report problems.
//!
//! A file belongs to take `T` when its stem parses as a [`TakeId`] and its extension
//! (case-insensitive) is one of the [`Part`]s. Audio may be `.wav` (BEAT) or
//! `.flac`/`.mp3`/`.ogg`. Hidden files and folders (`.name`) are skipped. Everything
//! else is reported as a [`Problem::Stray`] file; nothing here is fatal except an
//! unreadable folder. Takes are sorted by id, so the index is deterministic.

use crate::beat::{assign_splits, Split, SplitScheme, TakeId};
use crate::DataError;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// The six files of a BEAT take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Part {
    Bvh,
    Json,
    Wav,
    TextGrid,
    Csv,
    Txt,
}

impl Part {
    pub const ALL: [Part; 6] = [Part::Bvh, Part::Json, Part::Wav, Part::TextGrid, Part::Csv, Part::Txt];

    /// BEAT's extension for this part.
    pub fn ext(self) -> &'static str {
        match self {
            Part::Bvh => "bvh",
            Part::Json => "json",
            Part::Wav => "wav",
            Part::TextGrid => "TextGrid",
            Part::Csv => "csv",
            Part::Txt => "txt",
        }
    }

    /// What the part holds, for messages.
    pub fn what(self) -> &'static str {
        match self {
            Part::Bvh => "body motion",
            Part::Json => "face blendshapes",
            Part::Wav => "audio",
            Part::TextGrid => "word alignment",
            Part::Csv => "emotion labels",
            Part::Txt => "semantic labels",
        }
    }

    fn from_ext(ext: &str) -> Option<Part> {
        match ext.to_ascii_lowercase().as_str() {
            "bvh" => Some(Part::Bvh),
            "json" => Some(Part::Json),
            "wav" | "flac" | "mp3" | "ogg" => Some(Part::Wav),
            "textgrid" => Some(Part::TextGrid),
            "csv" => Some(Part::Csv),
            "txt" => Some(Part::Txt),
            _ => None,
        }
    }
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.ext())
    }
}

/// The files found for one take.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TakeFiles {
    pub id: TakeId,
    pub bvh: Option<PathBuf>,
    pub json: Option<PathBuf>,
    pub wav: Option<PathBuf>,
    pub textgrid: Option<PathBuf>,
    pub csv: Option<PathBuf>,
    pub txt: Option<PathBuf>,
}

impl TakeFiles {
    pub fn new(id: TakeId) -> Self {
        Self { id, bvh: None, json: None, wav: None, textgrid: None, csv: None, txt: None }
    }

    /// The take's files in `dir` under BEAT's names (`dir/{id}.bvh` ...), present or not.
    pub fn beat_layout(dir: &Path, id: TakeId) -> Self {
        let mut t = Self::new(id);
        for p in Part::ALL {
            *t.slot(p) = Some(dir.join(format!("{}.{}", t.id, p.ext())));
        }
        t
    }

    pub fn get(&self, part: Part) -> Option<&Path> {
        match part {
            Part::Bvh => self.bvh.as_deref(),
            Part::Json => self.json.as_deref(),
            Part::Wav => self.wav.as_deref(),
            Part::TextGrid => self.textgrid.as_deref(),
            Part::Csv => self.csv.as_deref(),
            Part::Txt => self.txt.as_deref(),
        }
    }

    fn slot(&mut self, part: Part) -> &mut Option<PathBuf> {
        match part {
            Part::Bvh => &mut self.bvh,
            Part::Json => &mut self.json,
            Part::Wav => &mut self.wav,
            Part::TextGrid => &mut self.textgrid,
            Part::Csv => &mut self.csv,
            Part::Txt => &mut self.txt,
        }
    }

    /// Parts this take lacks.
    pub fn missing(&self) -> Vec<Part> {
        Part::ALL.into_iter().filter(|p| self.get(*p).is_none()).collect()
    }

    /// True when body, face and audio are all present (what training needs).
    pub fn has_motion_face_audio(&self) -> bool {
        self.bvh.is_some() && self.json.is_some() && self.wav.is_some()
    }
}

/// Something an index found wrong; none of these stop indexing.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Problem {
    /// A take without one of its parts.
    Missing { take: String, part: Part },
    /// A file that is not part of any take.
    Stray { path: PathBuf, reason: String },
    /// Two files for the same part of the same take (the first, by path order, is used).
    Duplicate { take: String, part: Part, used: PathBuf, ignored: PathBuf },
    /// A speaker id outside the 30 English speakers.
    UnknownSpeaker { take: String },
    /// The name in the take id disagrees with the speaker table.
    SpeakerName { take: String, expected: String },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Problem::Missing { take, part } => write!(f, "{take}: missing .{} ({})", part.ext(), part.what()),
            Problem::Stray { path, reason } => write!(f, "{}: stray file ({reason})", path.display()),
            Problem::Duplicate { take, part, used, ignored } => {
                write!(f, "{take}: two .{} files; using {}, ignoring {}", part.ext(), used.display(), ignored.display())
            }
            Problem::UnknownSpeaker { take } => write!(f, "{take}: speaker id is not one of BEAT's 30 English speakers"),
            Problem::SpeakerName { take, expected } => {
                write!(f, "{take}: speaker name disagrees with BEAT's table (expected '{expected}')")
            }
        }
    }
}

/// All takes under a folder.
#[derive(Debug, Clone, Serialize)]
pub struct Index {
    pub root: PathBuf,
    /// Sorted by take id.
    pub takes: Vec<TakeFiles>,
    pub problems: Vec<Problem>,
}

impl Index {
    /// Each take's split under `scheme`, aligned with `takes`.
    pub fn splits(&self, scheme: SplitScheme) -> Vec<Split> {
        let ids: Vec<TakeId> = self.takes.iter().map(|t| t.id.clone()).collect();
        assign_splits(&ids, scheme)
    }

    /// The takes of one split.
    pub fn split(&self, scheme: SplitScheme, which: Split) -> Vec<&TakeFiles> {
        self.splits(scheme).into_iter().zip(&self.takes).filter(|(s, _)| *s == which).map(|(_, t)| t).collect()
    }

    /// The takes of one split that have body, face and audio (what training loads).
    pub fn usable(&self, scheme: SplitScheme, which: Split) -> Vec<&TakeFiles> {
        self.split(scheme, which).into_iter().filter(|t| t.has_motion_face_audio()).collect()
    }

    pub fn find(&self, id: &TakeId) -> Option<&TakeFiles> {
        self.takes.iter().find(|t| &t.id == id)
    }
}

/// Index `dir` recursively (module doc). Errors only when a folder cannot be read.
pub fn index_dir(dir: &Path) -> Result<Index, DataError> {
    let meta = std::fs::metadata(dir).map_err(|e| unigesture_io::IoError::new(dir, e))?;
    if !meta.is_dir() {
        return Err(DataError::Format { path: dir.to_path_buf(), message: "not a folder".into() });
    }
    let mut files = Vec::new();
    walk(dir, &mut files)?;
    files.sort();
    let mut takes: BTreeMap<TakeId, TakeFiles> = BTreeMap::new();
    let mut problems = Vec::new();
    for path in files {
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = path.extension().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let Some(part) = Part::from_ext(&ext) else {
            problems.push(Problem::Stray { path, reason: format!("extension '{ext}' is not a BEAT part") });
            continue;
        };
        let id = match TakeId::parse(&stem) {
            Ok(id) => id,
            Err(reason) => {
                problems.push(Problem::Stray { path, reason: format!("name is not a take id: {reason}") });
                continue;
            }
        };
        let entry = takes.entry(id.clone()).or_insert_with(|| TakeFiles::new(id.clone()));
        let slot = entry.slot(part);
        match slot {
            Some(used) => problems.push(Problem::Duplicate { take: id.to_string(), part, used: used.clone(), ignored: path }),
            None => *slot = Some(path),
        }
    }
    for t in takes.values() {
        let name = t.id.to_string();
        match t.id.speaker_info() {
            None => problems.push(Problem::UnknownSpeaker { take: name.clone() }),
            Some(s) if s.name != t.id.name => problems.push(Problem::SpeakerName { take: name.clone(), expected: s.name.to_string() }),
            Some(_) => {}
        }
        for part in t.missing() {
            problems.push(Problem::Missing { take: name.clone(), part });
        }
    }
    Ok(Index { root: dir.to_path_buf(), takes: takes.into_values().collect(), problems })
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), DataError> {
    let rd = std::fs::read_dir(dir).map_err(|e| unigesture_io::IoError::new(dir, e))?;
    for entry in rd {
        let entry = entry.map_err(|e| unigesture_io::IoError::new(dir, e))?;
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        let ft = entry.file_type().map_err(|e| unigesture_io::IoError::new(&path, e))?;
        if ft.is_dir() {
            walk(&path, out)?;
        } else if ft.is_file() || (ft.is_symlink() && path.is_file()) {
            out.push(path);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_parts_and_reports_problems() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir_all(d.join("2")).unwrap();
        std::fs::create_dir_all(d.join("5/sub")).unwrap();
        for p in Part::ALL {
            std::fs::write(d.join(format!("2/2_scott_0_1_1.{}", p.ext())), b"x").unwrap();
        }
        std::fs::write(d.join("5/sub/5_stewart_0_9_9.bvh"), b"x").unwrap();
        std::fs::write(d.join("5/sub/5_stewart_0_9_9.WAV"), b"x").unwrap();
        std::fs::write(d.join("5/notes.md"), b"x").unwrap();
        std::fs::write(d.join("5/readme.txt"), b"x").unwrap();
        std::fs::write(d.join("5/.DS_Store"), b"x").unwrap();
        std::fs::write(d.join("7_bob_0_1_1.json"), b"x").unwrap();
        std::fs::write(d.join("5/5_stewart_0_9_9.bvh"), b"x").unwrap();
        let idx = index_dir(d).unwrap();
        assert_eq!(idx.takes.len(), 3);
        assert_eq!(idx.takes[0].id.to_string(), "2_scott_0_1_1");
        assert!(idx.takes[0].missing().is_empty());
        let st = &idx.takes[1];
        assert_eq!(st.id.to_string(), "5_stewart_0_9_9");
        assert_eq!(st.missing(), vec![Part::Json, Part::TextGrid, Part::Csv, Part::Txt]);
        assert!(st.wav.as_ref().unwrap().ends_with("5_stewart_0_9_9.WAV"));
        let has = |f: &dyn Fn(&Problem) -> bool| idx.problems.iter().any(f);
        assert!(has(&|p| matches!(p, Problem::Missing { take, part: Part::Json } if take == "5_stewart_0_9_9")));
        assert!(has(&|p| matches!(p, Problem::Stray { path, .. } if path.ends_with("notes.md"))));
        assert!(has(&|p| matches!(p, Problem::Stray { path, .. } if path.ends_with("readme.txt"))));
        assert!(has(&|p| matches!(p, Problem::SpeakerName { take, expected } if take == "7_bob_0_1_1" && expected == "sophie")));
        assert!(!has(&|p| matches!(p, Problem::Stray { path, .. } if path.ends_with(".DS_Store"))));
        assert!(has(&|p| matches!(p, Problem::Duplicate { take, part: Part::Bvh, used, ignored }
            if take == "5_stewart_0_9_9" && used.ends_with("5/5_stewart_0_9_9.bvh") && ignored.ends_with("sub/5_stewart_0_9_9.bvh"))));
        assert_eq!(idx.usable(SplitScheme::Beat, Split::Test).len(), 1, "only 2_scott_0_1_1 is complete in test");
        assert_eq!(idx.usable(SplitScheme::Beat, Split::Train).len(), 0, "5_stewart lacks its face");
        let missing = idx.problems.iter().filter(|p| matches!(p, Problem::Missing { .. })).count();
        assert_eq!(missing, 4 + 5);
        let shown: Vec<String> = idx.problems.iter().map(|p| p.to_string()).collect();
        assert!(shown.iter().any(|s| s == "5_stewart_0_9_9: missing .json (face blendshapes)"), "{shown:?}");
    }

    #[test]
    fn missing_folder_is_an_error_naming_it() {
        let e = index_dir(Path::new("/nonexistent/beat")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/beat"), "{e}");
    }
}
