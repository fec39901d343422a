//! BVH (Biovision Hierarchy) reader and writer for any hierarchy.
//!
//! Accepted: LF or CRLF line ends; one or more ROOTs; any number of channels per joint in
//! any order (BEAT: ROOT 6, joints 3, XYZ; CMU and ZEGGS: ZYX); `End Site` blocks; joint
//! names with spaces (the rest of the `JOINT` line); channel names in any letter case.
//!
//! Real files lie, and the reader says how:
//! - `Frames: N` disagreeing with the rows present (real BEAT files declare 7669 and hold
//!   957): the rows present are read and a [`BvhWarningKind::FrameCountMismatch`] is returned.
//! - a last row with fewer values than channels (a truncated file): the row is dropped with
//!   a [`BvhWarningKind::TruncatedLastRow`].
//! - anything else wrong (text instead of a number, a short row in the middle, a broken
//!   hierarchy, a non-finite value, a non-positive frame time) is a [`BvhError`] naming the
//!   file, the 1-based line and the problem. The reader never panics and never recurses
//!   (an explicit stack), so garbage cannot overflow the stack.
//!
//! The writer prints offsets and motion values with 6 decimals (BEAT's own precision) and
//! the frame time with 8 (as BEAT's reference code does), tabs for indentation, LF line
//! ends, so `write(read(x))` reproduces hierarchy, offsets, channel order and values to
//! the printed precision.
//!
//! Parsing is hand-written (no BVH crate): the tolerant-but-exact error behaviour above is
//! the requirement and is most of the code either way.

use std::fmt::Write as _;
use std::path::Path;

use crate::rotation::{euler_to_mat, mat_mul, Axis, EulerOrder, Mat3, IDENTITY};

/// One channel of a joint, in the file's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
    /// Case-insensitive parse of a channel name.
    pub fn parse(s: &str) -> Option<Channel> {
        const ALL: [Channel; 6] =
            [Channel::Xposition, Channel::Yposition, Channel::Zposition, Channel::Xrotation, Channel::Yrotation, Channel::Zrotation];
        ALL.into_iter().find(|c| c.name().eq_ignore_ascii_case(s))
    }
    pub fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }
    pub fn is_position(self) -> bool {
        !self.is_rotation()
    }
    pub fn axis(self) -> Axis {
        match self {
            Channel::Xposition | Channel::Xrotation => Axis::X,
            Channel::Yposition | Channel::Yrotation => Axis::Y,
            Channel::Zposition | Channel::Zrotation => Axis::Z,
        }
    }
}

/// A joint of the hierarchy. Joints are stored depth-first, so a parent always precedes
/// its children.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// The `End Site` offset, if the joint has one.
    pub end_site: Option<[f64; 3]>,
}

impl Joint {
    /// The joint's Euler order from its rotation channels (completed with missing axes; see
    /// [`EulerOrder::from_rotation_axes`]). `XYZ` when the channels repeat an axis (the
    /// reader refuses such files, so this only concerns hand-built joints).
    pub fn rotation_order(&self) -> EulerOrder {
        let axes: Vec<Axis> = self.channels.iter().filter(|c| c.is_rotation()).map(|c| c.axis()).collect();
        EulerOrder::from_rotation_axes(&axes).unwrap_or(EulerOrder::XYZ)
    }
}

/// A parsed BVH file.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    pub joints: Vec<Joint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Number of frame rows in `motion` (rows actually present, not the header's claim).
    pub frames: usize,
    /// `frames × num_channels()` values, row-major, in channel order (degrees, file units).
    pub motion: Vec<f64>,
}

/// What the reader tolerated.
#[derive(Debug, Clone, PartialEq)]
pub enum BvhWarningKind {
    /// `Frames:` says `declared`, `found` rows are present; `found` are used.
    FrameCountMismatch { declared: usize, found: usize },
    /// The last row had `found` of `expected` values and was dropped.
    TruncatedLastRow { found: usize, expected: usize },
}

/// A tolerated problem, with the file and line it concerns.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhWarning {
    pub source: String,
    pub line: usize,
    pub kind: BvhWarningKind,
}

impl std::fmt::Display for BvhWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.kind {
            BvhWarningKind::FrameCountMismatch { declared, found } => {
                write!(f, "{}:{}: header declares {declared} frames but {found} rows are present; reading {found}", self.source, self.line)
            }
            BvhWarningKind::TruncatedLastRow { found, expected } => {
                write!(f, "{}:{}: last frame row has {found} of {expected} values (truncated file?); row dropped", self.source, self.line)
            }
        }
    }
}

/// Why a BVH could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    #[error(transparent)]
    Io(#[from] unigesture_io::IoError),
    #[error("{source_name}:{line}: {message}")]
    Parse { source_name: String, line: usize, message: String },
    /// An in-memory [`Bvh`] that cannot be written (inconsistent sizes, bad values).
    #[error("{path}: cannot write BVH: {message}")]
    Invalid { path: String, message: String },
}

/// Why an in-memory [`Bvh`] cannot be written ([`Bvh::validate`]): the first problem found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidBvh(pub String);

impl BvhError {
    fn at(source: &str, line: usize, message: impl Into<String>) -> Self {
        BvhError::Parse { source_name: source.to_string(), line, message: message.into() }
    }
    /// The 1-based line of a parse error.
    pub fn line(&self) -> Option<usize> {
        match self {
            BvhError::Parse { line, .. } => Some(*line),
            BvhError::Io(_) | BvhError::Invalid { .. } => None,
        }
    }
}

/// Token stream over the hierarchy part: (line, token, is_first_token_of_line).
struct Tokens<'a> {
    toks: Vec<(usize, &'a str)>,
    pos: usize,
    source: &'a str,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self, what: &str) -> Result<(usize, &'a str), BvhError> {
        match self.toks.get(self.pos) {
            Some(&t) => {
                self.pos += 1;
                Ok(t)
            }
            None => Err(BvhError::at(self.source, self.last_line, format!("unexpected end of file: expected {what}"))),
        }
    }
    fn peek(&self) -> Option<(usize, &'a str)> {
        self.toks.get(self.pos).copied()
    }
    /// The rest of the tokens on `line` joined with single spaces (a joint name).
    fn rest_of_line(&mut self, line: usize) -> String {
        let mut parts = Vec::new();
        while let Some((l, t)) = self.peek() {
            if l != line || t == "{" {
                break;
            }
            parts.push(t);
            self.pos += 1;
        }
        parts.join(" ")
    }
}

fn clip(t: &str) -> String {
    if t.chars().count() > 40 {
        format!("{}…", t.chars().take(40).collect::<String>())
    } else {
        t.to_string()
    }
}

#[inline]
fn parse_finite(t: &str) -> Option<f64> {
    t.parse::<f64>().ok().filter(|v| v.is_finite())
}

impl Bvh {
    /// Parse BVH text. `source` names the file in errors and warnings.
    pub fn parse(text: &str, source: &str) -> Result<(Bvh, Vec<BvhWarning>), BvhError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        // Split into lines once, remembering 1-based numbers; find MOTION.
        let mut lines = text.split('\n').enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
        let mut toks = Vec::new();
        let mut motion_line = None;
        for (no, l) in lines.by_ref() {
            let mut it = l.split_ascii_whitespace();
            if let Some(first) = it.next() {
                if first.eq_ignore_ascii_case("MOTION") {
                    motion_line = Some(no);
                    break;
                }
                toks.push((no, first));
                toks.extend(it.map(|t| (no, t)));
            }
        }
        let last_line = toks.last().map(|t| t.0).unwrap_or(1);
        let mut tk = Tokens { toks, pos: 0, source, last_line };
        let joints = parse_hierarchy(&mut tk)?;
        let motion_line =
            motion_line.ok_or_else(|| BvhError::at(source, last_line, "no MOTION section (file truncated in the hierarchy?)"))?;
        let nch: usize = joints.iter().map(|j| j.channels.len()).sum();

        // Header lines: "Frames: N" and "Frame Time: t".
        let mut header = |what: &str| -> Result<(usize, &str), BvhError> {
            for (no, l) in lines.by_ref() {
                if !l.trim().is_empty() {
                    return Ok((no, l.trim()));
                }
            }
            Err(BvhError::at(source, motion_line, format!("unexpected end of file: expected '{what}'")))
        };
        let (fl, frames_text) = header("Frames: N")?;
        let declared = strip_key(frames_text, "Frames:")
            .ok_or_else(|| BvhError::at(source, fl, format!("expected 'Frames: N', found '{}'", clip(frames_text))))?;
        let declared: usize = declared
            .parse()
            .map_err(|_| BvhError::at(source, fl, format!("frame count '{}' is not a non-negative integer", clip(declared))))?;
        let (tl, time_text) = header("Frame Time: t")?;
        let ft = strip_key(time_text, "Frame Time:")
            .ok_or_else(|| BvhError::at(source, tl, format!("expected 'Frame Time: t', found '{}'", clip(time_text))))?;
        let frame_time = parse_finite(ft)
            .filter(|v| *v > 0.0)
            .ok_or_else(|| BvhError::at(source, tl, format!("frame time '{}' is not a positive number", clip(ft))))?;

        // Rows.
        let mut motion = Vec::with_capacity(nch * declared.min(1 << 20));
        let mut warnings = Vec::new();
        let mut frames = 0usize;
        let rest: Vec<(usize, &str)> = lines.collect();
        let last_nonempty = rest.iter().rposition(|(_, l)| !l.trim().is_empty());
        for (k, &(no, l)) in rest.iter().enumerate() {
            let start = motion.len();
            let mut count = 0usize;
            let mut bad: Option<&str> = None;
            for t in l.split_ascii_whitespace() {
                count += 1;
                if count > nch {
                    continue;
                }
                match parse_finite(t) {
                    Some(v) => motion.push(v),
                    None => {
                        if bad.is_none() {
                            bad = Some(t);
                        }
                    }
                }
            }
            if count == 0 {
                continue;
            }
            let is_last = Some(k) == last_nonempty;
            if is_last && count < nch {
                motion.truncate(start);
                warnings.push(BvhWarning {
                    source: source.to_string(),
                    line: no,
                    kind: BvhWarningKind::TruncatedLastRow { found: count, expected: nch },
                });
                break;
            }
            if let Some(t) = bad {
                let what = if t.parse::<f64>().is_ok() { "non-finite value" } else { "not a number" };
                return Err(BvhError::at(source, no, format!("frame row {}: '{}' is {what}", frames + 1, clip(t))));
            }
            if count != nch {
                return Err(BvhError::at(
                    source,
                    no,
                    format!("frame row {} has {count} values, the hierarchy declares {nch} channels", frames + 1),
                ));
            }
            frames += 1;
        }
        if declared != frames {
            warnings.insert(
                0,
                BvhWarning { source: source.to_string(), line: fl, kind: BvhWarningKind::FrameCountMismatch { declared, found: frames } },
            );
        }
        Ok((Bvh { joints, frame_time, frames, motion }, warnings))
    }

    /// Read and parse a file (errors name the path).
    pub fn read(path: impl AsRef<Path>) -> Result<(Bvh, Vec<BvhWarning>), BvhError> {
        let path = path.as_ref();
        let bytes = unigesture_io::read(path)?;
        let name = path.display().to_string();
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
            BvhError::at(&name, line, "not UTF-8 text (is this a BVH file?)")
        })?;
        Bvh::parse(text, &name)
    }

    /// Serialise (6 decimals for offsets and values, 8 for the frame time, LF).
    pub fn to_bvh_string(&self) -> String {
        let mut s = String::with_capacity(64 * self.joints.len() + self.motion.len() * 11 + 64);
        s.push_str("HIERARCHY\n");
        // Children lists preserve stored (depth-first) order.
        let n = self.joints.len();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(p) = j.parent.filter(|&p| p < n && p != i) {
                children[p].push(i);
            }
        }
        // Explicit stack: (joint, depth, opened).
        let mut stack: Vec<(usize, usize, bool)> = Vec::new();
        for i in (0..n).rev() {
            if self.joints[i].parent.is_none_or(|p| p >= n || p == i) {
                stack.push((i, 0, false));
            }
        }
        while let Some((i, depth, opened)) = stack.pop() {
            let j = &self.joints[i];
            let ind = "\t".repeat(depth);
            if opened {
                if let Some(e) = j.end_site {
                    let _ = writeln!(s, "{ind}\tEnd Site\n{ind}\t{{");
                    let _ = writeln!(s, "{ind}\t\tOFFSET {:.6} {:.6} {:.6}", e[0], e[1], e[2]);
                    let _ = writeln!(s, "{ind}\t}}");
                }
                let _ = writeln!(s, "{ind}}}");
                continue;
            }
            let kw = if depth == 0 { "ROOT" } else { "JOINT" };
            let _ = writeln!(s, "{ind}{kw} {}\n{ind}{{", j.name);
            let _ = writeln!(s, "{ind}\tOFFSET {:.6} {:.6} {:.6}", j.offset[0], j.offset[1], j.offset[2]);
            if !j.channels.is_empty() || depth == 0 {
                let _ = write!(s, "{ind}\tCHANNELS {}", j.channels.len());
                for c in &j.channels {
                    s.push(' ');
                    s.push_str(c.name());
                }
                s.push('\n');
            }
            stack.push((i, depth, true));
            for &c in children[i].iter().rev() {
                stack.push((c, depth + 1, false));
            }
        }
        let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: {:.8}", self.frames, self.frame_time);
        let nch = self.num_channels();
        if nch > 0 {
            for row in self.motion.chunks(nch).take(self.frames) {
                for (k, v) in row.iter().enumerate() {
                    if k > 0 {
                        s.push(' ');
                    }
                    push_fixed6(&mut s, *v);
                }
                s.push('\n');
            }
        }
        s
    }

    /// Check that the struct describes a writable file: at least one joint, parents before
    /// children, `motion.len() == frames × num_channels()`, finite values, positive frame
    /// time, names without line breaks.
    pub fn validate(&self) -> Result<(), InvalidBvh> {
        self.problem().map_err(InvalidBvh)
    }

    fn problem(&self) -> Result<(), String> {
        if self.joints.is_empty() {
            return Err("no joints".into());
        }
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(p) = j.parent {
                if p >= i {
                    return Err(format!("joint {i} '{}' has parent {p}, which does not precede it", j.name));
                }
            }
            if j.name.trim().is_empty() || j.name.contains(['\n', '\r', '{', '}']) {
                return Err(format!("joint {i} has an unusable name {:?}", j.name));
            }
            if j.offset.iter().chain(j.end_site.iter().flatten()).any(|v| !v.is_finite()) {
                return Err(format!("joint '{}' has a non-finite offset", j.name));
            }
        }
        if self.joints[0].parent.is_some() {
            return Err("the first joint is not a root".into());
        }
        let nch = self.num_channels();
        if self.motion.len() != self.frames * nch {
            return Err(format!("{} motion values for {} frames × {nch} channels", self.motion.len(), self.frames));
        }
        if !(self.frame_time > 0.0 && self.frame_time.is_finite()) {
            return Err(format!("frame time {} is not positive", self.frame_time));
        }
        if let Some(i) = self.motion.iter().position(|v| !v.is_finite()) {
            return Err(format!("non-finite value in frame {}, channel {}", i / nch.max(1), i % nch.max(1)));
        }
        Ok(())
    }

    /// Write atomically (temp file + rename) after [`Bvh::validate`].
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), BvhError> {
        let path = path.as_ref();
        self.validate().map_err(|e| BvhError::Invalid { path: path.display().to_string(), message: e.0 })?;
        unigesture_io::write_atomic(path, self.to_bvh_string().as_bytes())?;
        Ok(())
    }

    /// Total channels per frame.
    pub fn num_channels(&self) -> usize {
        self.joints.iter().map(|j| j.channels.len()).sum()
    }

    /// Frames per second, `1 / frame_time`, snapped to the nearest integer when within
    /// 0.01 of it (files print `0.008333` for 120 fps).
    pub fn fps(&self) -> f64 {
        snap_fps(1.0 / self.frame_time)
    }

    /// Duration in seconds (`frames × frame_time`).
    pub fn duration(&self) -> f64 {
        self.frames as f64 * self.frame_time
    }

    /// The values of frame `i` (panics if `i >= frames`, like slice indexing).
    pub fn frame(&self, i: usize) -> &[f64] {
        let n = self.num_channels();
        &self.motion[i * n..(i + 1) * n]
    }

    /// Index of joint `joint`'s first channel within a frame row.
    pub fn channel_offset(&self, joint: usize) -> usize {
        self.joints[..joint].iter().map(|j| j.channels.len()).sum()
    }

    /// Channel offsets of every joint (one pass).
    pub fn channel_offsets(&self) -> Vec<usize> {
        let mut o = Vec::with_capacity(self.joints.len());
        let mut acc = 0;
        for j in &self.joints {
            o.push(acc);
            acc += j.channels.len();
        }
        o
    }

    /// Joint index by exact name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Local rotation of `joint` in frame `frame`: the product of its rotation channels in
    /// file order (identity if it has none).
    pub fn local_rotation(&self, frame: usize, joint: usize) -> Mat3 {
        let off = self.channel_offset(joint);
        local_rotation_from(&self.joints[joint], &self.frame(frame)[off..])
    }

    /// Local rotations of all joints in frame `frame`.
    pub fn local_rotations(&self, frame: usize) -> Vec<Mat3> {
        let row = self.frame(frame);
        let mut off = 0;
        self.joints
            .iter()
            .map(|j| {
                let r = local_rotation_from(j, &row[off..]);
                off += j.channels.len();
                r
            })
            .collect()
    }

    /// The position channels of `joint` in frame `frame` as `[x, y, z]` (missing axes 0).
    pub fn position_channels(&self, frame: usize, joint: usize) -> [f64; 3] {
        let off = self.channel_offset(joint);
        let row = &self.frame(frame)[off..];
        let mut p = [0.0; 3];
        for (k, c) in self.joints[joint].channels.iter().enumerate() {
            if c.is_position() {
                p[c.axis().index()] = row[k];
            }
        }
        p
    }

    /// Global joint positions of frame `frame`, honouring position channels on every joint
    /// (local translation = OFFSET + position channels) — the general form; for the fixed
    /// skeleton fast path see [`crate::skeleton::Skeleton::fk`].
    pub fn global_positions(&self, frame: usize) -> Vec<[f64; 3]> {
        let n = self.joints.len();
        let mut grot = vec![IDENTITY; n];
        let mut gpos = vec![[0.0; 3]; n];
        let rots = self.local_rotations(frame);
        for i in 0..n {
            let j = &self.joints[i];
            let p = self.position_channels(frame, i);
            let t = [j.offset[0] + p[0], j.offset[1] + p[1], j.offset[2] + p[2]];
            match j.parent.filter(|&q| q < i) {
                None => {
                    gpos[i] = t;
                    grot[i] = rots[i];
                }
                Some(q) => {
                    let v = crate::rotation::mat_vec(&grot[q], &t);
                    gpos[i] = [gpos[q][0] + v[0], gpos[q][1] + v[1], gpos[q][2] + v[2]];
                    grot[i] = mat_mul(&grot[q], &rots[i]);
                }
            }
        }
        gpos
    }
}

/// Append `v` with exactly 6 decimals, as `format!("{v:.6}")` does (up to the sign of
/// values that round to zero, printed "0.000000"). Hand-written because the std formatter
/// dominated write time (about 3× slower); |v| ≥ 1e12 and non-finite values use std.
fn push_fixed6(s: &mut String, v: f64) {
    if !(v.abs() < 1e12) {
        let _ = write!(s, "{v:.6}");
        return;
    }
    let m = (v * 1e6).round() as i64;
    if m < 0 {
        s.push('-');
    }
    let m = m.unsigned_abs();
    let (int, frac) = (m / 1_000_000, m % 1_000_000);
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    let mut n = int;
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    let mut f = [b'0'; 7];
    f[0] = b'.';
    let mut n = frac;
    for k in (1..7).rev() {
        f[k] = b'0' + (n % 10) as u8;
        n /= 10;
    }
    // Only ASCII digits, '.' and '-' are pushed.
    s.push_str(std::str::from_utf8(&buf[i..]).unwrap_or("0"));
    s.push_str(std::str::from_utf8(&f).unwrap_or(".000000"));
}

/// Snap `fps` to the nearest integer when within 0.01 of it.
pub fn snap_fps(fps: f64) -> f64 {
    let r = fps.round();
    if (fps - r).abs() < 0.01 && r > 0.0 {
        r
    } else {
        fps
    }
}

fn local_rotation_from(j: &Joint, values: &[f64]) -> Mat3 {
    let mut r = IDENTITY;
    let mut angles = [0.0; 3];
    let mut axes = Vec::with_capacity(3);
    for (k, c) in j.channels.iter().enumerate() {
        if c.is_rotation() {
            if axes.len() < 3 {
                angles[axes.len()] = values[k];
            }
            axes.push(c.axis());
        }
    }
    if axes.len() <= 3 {
        if let Some(order) = EulerOrder::from_rotation_axes(&axes) {
            return euler_to_mat(order, angles);
        }
    }
    // Repeated axes (not produced by our reader): multiply in file order.
    for (k, c) in j.channels.iter().enumerate() {
        if c.is_rotation() {
            let m = crate::rotation::axis_rotation(c.axis().index(), values[k].to_radians());
            r = mat_mul(&r, &m);
        }
    }
    r
}

fn strip_key<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    // Case-insensitive, tolerant of spacing ("Frame Time:", "Frame  Time :").
    let squash: String = line.chars().filter(|c| !c.is_whitespace()).collect();
    let key_sq: String = key.chars().filter(|c| !c.is_whitespace()).collect();
    if squash.len() < key_sq.len() || !squash[..key_sq.len()].eq_ignore_ascii_case(&key_sq) {
        return None;
    }
    let colon = line.find(':')?;
    Some(line[colon + 1..].trim())
}

fn parse_hierarchy(tk: &mut Tokens) -> Result<Vec<Joint>, BvhError> {
    let source = tk.source;
    let (line, t) = tk.next("HIERARCHY")?;
    if !t.eq_ignore_ascii_case("HIERARCHY") {
        return Err(BvhError::at(source, line, format!("expected HIERARCHY, found '{}' (not a BVH file?)", clip(t))));
    }
    let mut joints: Vec<Joint> = Vec::new();
    // Stack of open blocks: Some(joint index) or None for an End Site.
    let mut stack: Vec<Option<usize>> = Vec::new();
    // Whether the most recent JOINT/ROOT/End Site still waits for its '{'.
    let mut pending: Option<(usize, Option<usize>)> = None;
    let mut end_site_offset: Option<[f64; 3]> = None;
    loop {
        let Some((line, t)) = tk.peek() else {
            if !stack.is_empty() || pending.is_some() {
                return Err(BvhError::at(source, tk.last_line, "unexpected end of hierarchy: unclosed '{'"));
            }
            break;
        };
        tk.pos += 1;
        if let Some((pl, target)) = pending {
            if t != "{" {
                return Err(BvhError::at(source, line, format!("expected '{{' after line {pl}, found '{}'", clip(t))));
            }
            stack.push(target);
            pending = None;
            if target.is_none() {
                end_site_offset = None;
            }
            continue;
        }
        let in_end_site = matches!(stack.last(), Some(None));
        let upper = t.to_ascii_uppercase();
        match upper.as_str() {
            "ROOT" | "JOINT" => {
                if in_end_site {
                    return Err(BvhError::at(source, line, "JOINT inside an End Site"));
                }
                if upper == "ROOT" && !stack.is_empty() {
                    return Err(BvhError::at(source, line, "ROOT inside another joint (missing '}'?)"));
                }
                if upper == "JOINT" && stack.is_empty() {
                    return Err(BvhError::at(source, line, "JOINT outside any ROOT (extra '}'?)"));
                }
                let name = tk.rest_of_line(line);
                if name.is_empty() {
                    return Err(BvhError::at(source, line, format!("{t} without a name")));
                }
                let parent = stack.last().copied().flatten();
                joints.push(Joint { name, parent, offset: [0.0; 3], channels: Vec::new(), end_site: None });
                pending = Some((line, Some(joints.len() - 1)));
            }
            "END" => {
                let (l2, site) = tk.next("Site")?;
                if !site.eq_ignore_ascii_case("Site") {
                    return Err(BvhError::at(source, l2, format!("expected 'End Site', found 'End {}'", clip(site))));
                }
                match stack.last() {
                    Some(Some(_)) => pending = Some((line, None)),
                    _ => return Err(BvhError::at(source, line, "End Site outside a joint")),
                }
            }
            "OFFSET" => {
                let mut o = [0.0; 3];
                for (k, v) in o.iter_mut().enumerate() {
                    // The three numbers belong on the OFFSET's line; say so at that line.
                    match tk.peek() {
                        Some((l, t)) if l == line => {
                            tk.pos += 1;
                            *v = parse_finite(t).ok_or_else(|| {
                                BvhError::at(source, line, format!("OFFSET value {} is not a number: '{}'", k + 1, clip(t)))
                            })?;
                        }
                        _ => {
                            return Err(BvhError::at(source, line, format!("OFFSET has {k} of 3 values")));
                        }
                    }
                }
                match stack.last() {
                    Some(Some(j)) => joints[*j].offset = o,
                    Some(None) => end_site_offset = Some(o),
                    None => return Err(BvhError::at(source, line, "OFFSET outside a joint")),
                }
            }
            "CHANNELS" => {
                let Some(Some(j)) = stack.last().copied() else {
                    return Err(BvhError::at(source, line, "CHANNELS outside a joint"));
                };
                let (nl, nt) = tk.next("a channel count")?;
                let n: usize = nt
                    .parse()
                    .ok()
                    .filter(|&n| n <= 64)
                    .ok_or_else(|| BvhError::at(source, nl, format!("bad channel count '{}'", clip(nt))))?;
                let mut chans = Vec::with_capacity(n);
                for _ in 0..n {
                    let (cl, ct) = tk.next("a channel name")?;
                    let c = Channel::parse(ct).ok_or_else(|| {
                        BvhError::at(source, cl, format!("unknown channel '{}' (CHANNELS {n} declares {n} names)", clip(ct)))
                    })?;
                    if chans.contains(&c) {
                        return Err(BvhError::at(source, cl, format!("channel {} repeated", c.name())));
                    }
                    chans.push(c);
                }
                joints[j].channels = chans;
            }
            "}" => match stack.pop() {
                Some(None) => {
                    let Some(Some(j)) = stack.last().copied() else {
                        return Err(BvhError::at(source, line, "End Site outside a joint"));
                    };
                    joints[j].end_site = Some(end_site_offset.unwrap_or([0.0; 3]));
                }
                Some(Some(_)) => {}
                None => return Err(BvhError::at(source, line, "unbalanced '}'")),
            },
            "{" => return Err(BvhError::at(source, line, "unexpected '{'")),
            _ => {
                return Err(BvhError::at(
                    source,
                    line,
                    format!("unexpected '{}' in the hierarchy (expected JOINT, End Site, OFFSET, CHANNELS or '}}')", clip(t)),
                ))
            }
        }
    }
    if joints.is_empty() {
        return Err(BvhError::at(source, tk.last_line, "hierarchy has no ROOT"));
    }
    Ok(joints)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n\tJOINT Spine\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n\tJOINT Left Leg\n\t{\n\t\tOFFSET 3 -2 0\n\t\tCHANNELS 3 Xrotation Yrotation Zrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 -20 0\n\t\t}\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.033333\n1 2 3 10 20 30 0 0 0 1 2 3\n4 5 6 -10 -20 -30 90 0 0 4 5 6\n";

    #[test]
    fn parses_small_file() {
        let (b, w) = Bvh::parse(SMALL, "small.bvh").unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(b.joints.len(), 3);
        assert_eq!(b.joints[2].name, "Left Leg");
        assert_eq!(b.joints[2].parent, Some(0));
        assert_eq!(b.joints[1].end_site, Some([0.0, 5.0, 0.0]));
        assert_eq!(b.joints[0].rotation_order(), EulerOrder::ZYX);
        assert_eq!(b.joints[1].rotation_order(), EulerOrder::ZXY);
        assert_eq!(b.num_channels(), 12);
        assert_eq!(b.frames, 2);
        assert_eq!(b.fps(), 30.0);
        assert_eq!(b.frame(1)[6], 90.0);
        assert_eq!(b.channel_offset(2), 9);
        assert_eq!(b.joint_index("Spine"), Some(1));
    }

    #[test]
    fn crlf_equals_lf() {
        let crlf = SMALL.replace('\n', "\r\n");
        let (a, _) = Bvh::parse(SMALL, "a").unwrap();
        let (b, _) = Bvh::parse(&crlf, "b").unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn round_trip_small() {
        let (a, _) = Bvh::parse(SMALL, "a").unwrap();
        let s = a.to_bvh_string();
        let (b, w) = Bvh::parse(&s, "b").unwrap();
        assert!(w.is_empty());
        assert_eq!(a.joints, b.joints);
        assert_eq!(a.motion, b.motion);
        assert!((a.frame_time - b.frame_time).abs() < 1e-8);
        assert_eq!(s, b.to_bvh_string());
    }

    #[test]
    fn header_disagreement_is_a_warning() {
        let t = SMALL.replace("Frames: 2", "Frames: 7669");
        let (b, w) = Bvh::parse(&t, "take.bvh").unwrap();
        assert_eq!(b.frames, 2);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].kind, BvhWarningKind::FrameCountMismatch { declared: 7669, found: 2 });
        assert_eq!(w[0].line, 26);
        let msg = w[0].to_string();
        assert!(msg.contains("take.bvh:26") && msg.contains("7669"), "{msg}");
    }

    #[test]
    fn truncated_last_row_is_dropped() {
        let t = format!("{}7 8 9 1 2\n\n", SMALL.replace("Frames: 2", "Frames: 3"));
        let (b, w) = Bvh::parse(&t, "cut.bvh").unwrap();
        assert_eq!(b.frames, 2);
        assert_eq!(b.motion.len(), 24);
        assert!(w.iter().any(|w| w.kind == BvhWarningKind::TruncatedLastRow { found: 5, expected: 12 } && w.line == 30));
        assert!(w.iter().any(|w| matches!(w.kind, BvhWarningKind::FrameCountMismatch { declared: 3, found: 2 })));
    }

    #[test]
    fn errors_name_file_and_line() {
        let cases: Vec<(String, usize, &str)> = vec![
            (SMALL.replace("4 5 6 -10", "4 5 six -10"), 29, "not a number"),
            (SMALL.replace("1 2 3 10 20 30 0 0 0 1 2 3", "1 2 3 10 20"), 28, "has 5 values"),
            (SMALL.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), 8, "OFFSET"),
            (SMALL.replace("Zrotation Xrotation Yrotation", "Zrotation Wrotation Yrotation"), 9, "unknown channel"),
            (SMALL.replace("Frame Time: 0.033333", "Frame Time: 0"), 27, "frame time"),
            (SMALL.replace("Frames: 2", "Frames: many"), 26, "frame count"),
            (SMALL.replace("1 2 3 10", "1 2 nan 10"), 28, "non-finite"),
            (SMALL.replace("\t}\n\tJOINT Left", "\t}\n\t}\n\tJOINT Left"), 16, "JOINT outside"),
            (SMALL.replacen("HIERARCHY", "HIERARCHIE", 1), 1, "HIERARCHY"),
        ];
        for (text, line, needle) in cases {
            let e = Bvh::parse(&text, "bad.bvh").unwrap_err();
            let msg = e.to_string();
            assert!(msg.starts_with(&format!("bad.bvh:{line}:")), "{msg}");
            assert!(msg.contains(needle), "{msg} lacks {needle}");
        }
    }

    #[test]
    fn never_panics_on_truncated_or_garbled_input() {
        // Every prefix, and many single-byte corruptions: Ok or Err, never a panic.
        let bytes = SMALL.as_bytes();
        for cut in 0..bytes.len() {
            let s = String::from_utf8_lossy(&bytes[..cut]);
            let _ = Bvh::parse(&s, "cut");
        }
        let garble = [b'{', b'}', b'x', b' ', b'\n', b'-', b'9', b'.', 0u8];
        for pos in (0..bytes.len()).step_by(3) {
            for &g in &garble {
                let mut b = bytes.to_vec();
                b[pos] = g;
                let s = String::from_utf8_lossy(&b);
                if let Ok((bvh, _)) = Bvh::parse(&s, "garbled") {
                    assert_eq!(bvh.motion.len(), bvh.frames * bvh.num_channels());
                    let _ = bvh.to_bvh_string();
                    for f in 0..bvh.frames {
                        let _ = bvh.global_positions(f);
                    }
                }
            }
        }
        // Deep nesting does not overflow the stack.
        let mut deep = String::from("HIERARCHY\nROOT r\n{\n");
        for i in 0..100_000 {
            deep.push_str(&format!("JOINT j{i}\n{{\n"));
        }
        assert!(Bvh::parse(&deep, "deep").is_err());
    }

    #[test]
    fn write_refuses_inconsistent_structs() {
        let (mut b, _) = Bvh::parse(SMALL, "a").unwrap();
        assert!(b.validate().is_ok());
        let dir = std::env::temp_dir().join(format!("ug-motion-{}", std::process::id()));
        b.motion.pop();
        let e = b.write(dir.join("x.bvh")).unwrap_err().to_string();
        assert!(e.contains("x.bvh") && e.contains("23 motion values"), "{e}");
        b.motion.push(f64::NAN);
        assert!(b.validate().unwrap_err().0.contains("frame 1, channel 11"));
        assert!(!dir.join("x.bvh").exists());
    }

    #[test]
    fn fixed6_matches_std_formatting() {
        let mut vals = vec![0.0, 1.0, -1.0, 0.5e-6, 1.5e-6, 123.4567895, -0.000001, 9.9999999, 999999.999999, 1e12, -3e15, f64::MAX];
        let mut x: f64 = 0.3;
        for _ in 0..20000 {
            x = (x * 3.9 * (1.0 - x)).abs(); // chaotic sequence in (0, 1)
            vals.push((x - 0.5) * 720.0);
            vals.push(((x * 1e6).round() / 1e6 - 0.5) * 3.0);
        }
        for v in vals {
            let mut s = String::new();
            push_fixed6(&mut s, v);
            let std = format!("{v:.6}");
            let std = if std == "-0.000000" { "0.000000".to_string() } else { std };
            // Equal text, or (for exact ties of the binary value) one unit in the last place.
            if s != std {
                let (a, b): (f64, f64) = (s.parse().unwrap(), std.parse().unwrap());
                assert!((a - b).abs() <= 1.0000001e-6, "{v}: {s} vs {std}");
            }
        }
    }

    #[test]
    fn global_positions_small() {
        let (b, _) = Bvh::parse(SMALL, "a").unwrap();
        // Frame 1: root at (4,5,6) rotated by ZYX (-10,-20,-30); Spine local Z 90.
        let p = b.global_positions(1);
        assert_eq!(p[0], [4.0, 5.0, 6.0]);
        let r = euler_to_mat(EulerOrder::ZYX, [-10.0, -20.0, -30.0]);
        let v = crate::rotation::mat_vec(&r, &[0.0, 10.0, 0.0]);
        for k in 0..3 {
            assert!((p[1][k] - (b.frame(1)[k] + v[k])).abs() < 1e-12);
        }
    }
}
