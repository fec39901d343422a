//! [`write_outputs`]: every output of one generated result, from the motion/face crates' types.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use unigesture_audio::Waveform;
use unigesture_face::FaceAnim;
use unigesture_motion::rotation::{mat_mul, mat_to_euler, mat_to_quat, transpose, EulerOrder};
use unigesture_motion::{BodyMotion, Bvh, Skeleton};

use crate::clip::{Clip, FaceCurves};
use crate::npz::NpyArray;
use crate::preview::PreviewOptions;
use crate::ExportError;

/// One generated result as the pipeline holds it.
#[derive(Debug, Clone)]
pub struct Animation<'a> {
    /// Hierarchy and channel layout of the BVH to write (e.g. `unigesture_motion::beat_bvh()`);
    /// the skeleton is `Skeleton::from_bvh(template)`.
    pub template: &'a Bvh,
    pub body: &'a BodyMotion,
    pub face: Option<&'a FaceAnim>,
    /// The input speech, embedded in the HTML viewer.
    pub audio: Option<&'a Waveform>,
    /// Caller's metadata (model, config, seed, timings, ...), copied into `stem_meta.json`.
    pub meta: Value,
}

/// `--preview png|gif`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreviewKind {
    Png,
    Gif,
}

impl std::str::FromStr for PreviewKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "png" => Ok(Self::Png),
            "gif" => Ok(Self::Gif),
            _ => Err(format!("unknown preview '{s}' (expected png or gif)")),
        }
    }
}

/// Which files [`write_outputs`] writes and how.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct OutputOptions {
    pub bvh: bool,
    pub face_json: bool,
    pub arkit_csv: bool,
    pub glb: bool,
    pub npz: bool,
    pub html: bool,
    pub meta: bool,
    pub preview: Option<PreviewKind>,
    pub preview_options: PreviewOptions,
    /// Skeleton units per metre (BEAT: centimetres, 100); the .glb is written in metres.
    pub units_per_meter: f32,
    /// Viewer title; the stem when `None`.
    pub title: Option<String>,
}

impl Default for OutputOptions {
    fn default() -> Self {
        Self {
            bvh: true,
            face_json: true,
            arkit_csv: true,
            glb: true,
            npz: true,
            html: true,
            meta: true,
            preview: None,
            preview_options: PreviewOptions::default(),
            units_per_meter: 100.0,
            title: None,
        }
    }
}

fn out_err(path: &Path, e: impl std::error::Error + Send + Sync + 'static) -> ExportError {
    ExportError::Output { path: path.to_path_buf(), source: Box::new(e) }
}

impl Animation<'_> {
    /// The plain-array [`Clip`] the writers consume: global positions from the motion crate's
    /// forward kinematics (root x/z relative to the first frame, as [`BodyMotion`] stores it),
    /// root translation `root + offset_root` (its FK convention), rotations as quaternions.
    pub fn to_clip(&self, units_per_meter: f32) -> Result<Clip, ExportError> {
        let skel = Skeleton::from_bvh(self.template);
        let b = self.body;
        let nj = skel.num_joints();
        if b.joints != nj {
            return Err(ExportError::invalid("animation", format!("the motion has {} joints, the skeleton {nj}", b.joints)));
        }
        if b.rotations.len() != b.frames() * nj {
            return Err(ExportError::invalid(
                "animation",
                format!("{} rotations for {} frames × {nj} joints", b.rotations.len(), b.frames()),
            ));
        }
        let o = skel.offsets[0];
        let f32x3 = |p: &[f64; 3]| p.map(|v| v as f32);
        let face = match self.face {
            None => None,
            Some(f) => {
                f.validate().map_err(ExportError::Face)?;
                Some(FaceCurves { fps: f.fps as f32, names: f.names.clone(), weights: f.weights.clone() })
            }
        };
        let clip = Clip {
            fps: b.fps as f32,
            joint_names: skel.names.clone(),
            parents: skel.parents.clone(),
            offsets: skel.offsets.iter().map(f32x3).collect(),
            root_translation: b.root.iter().map(|r| [(r[0] + o[0]) as f32, (r[1] + o[1]) as f32, (r[2] + o[2]) as f32]).collect(),
            rotations: b
                .rotations
                .iter()
                .map(|m| {
                    let [w, x, y, z] = mat_to_quat(m);
                    [x as f32, y as f32, z as f32, w as f32]
                })
                .collect(),
            positions: b.global_positions(&skel).iter().map(f32x3).collect(),
            face,
            end_site_parents: (0..nj).filter(|&j| skel.end_sites[j].is_some()).collect(),
            end_site_positions: (0..b.frames())
                .flat_map(|f| {
                    let (gpos, grot) = skel.fk_with_rotations(b.root[f], &b.rotations[f * nj..(f + 1) * nj]);
                    skel.end_site_positions(&gpos, &grot)
                })
                .map(|p| f32x3(&p))
                .collect(),
            units_per_meter,
        };
        clip.validate()?;
        Ok(clip)
    }

    /// Head yaw, pitch, roll (radians) per frame for the Live Link CSV: the head joint's
    /// rotation relative to the root, `G_root⁻¹ · G_head`, as Y-X-Z Euler angles.
    pub fn head_rotations(&self, skel: &Skeleton) -> Option<Vec<[f32; 3]>> {
        let head = skel.joint_index("Head")?;
        let nj = skel.num_joints();
        let b = self.body;
        let mut out = Vec::with_capacity(b.frames());
        for f in 0..b.frames() {
            let (_, g) = skel.fk_with_rotations(b.root[f], &b.rotations[f * nj..(f + 1) * nj]);
            let rel = mat_mul(&transpose(&g[0]), &g[head]);
            let [yaw, pitch, roll] = mat_to_euler(EulerOrder::YXZ, &rel);
            out.push([yaw.to_radians() as f32, pitch.to_radians() as f32, roll.to_radians() as f32]);
        }
        Some(out)
    }

    /// The arrays of `stem.npz` (names and shapes in [`write_outputs`]' docs).
    pub fn npz_arrays(&self, clip: &Clip) -> Vec<(String, NpyArray)> {
        let (nf, nj) = (clip.frames(), clip.joints());
        let b = self.body;
        let mut a = vec![
            ("fps".to_string(), NpyArray::f32(&[], vec![clip.fps])),
            ("joint_names".to_string(), NpyArray::strings(clip.joint_names.clone())),
            ("parents".to_string(), NpyArray::i32(&[nj], clip.parents.iter().map(|p| p.map_or(-1, |p| p as i32)).collect())),
            ("offsets".to_string(), NpyArray::f32(&[nj, 3], clip.offsets.iter().flatten().copied().collect())),
            ("root".to_string(), NpyArray::f32(&[nf, 3], b.root.iter().flatten().map(|&v| v as f32).collect())),
            ("origin_xz".to_string(), NpyArray::f32(&[2], b.origin.iter().map(|&v| v as f32).collect())),
            ("rotations".to_string(), NpyArray::f32(&[nf, nj, 3, 3], b.rotations.iter().flatten().flatten().map(|&v| v as f32).collect())),
            ("quaternions_xyzw".to_string(), NpyArray::f32(&[nf, nj, 4], clip.rotations.iter().flatten().copied().collect())),
            ("positions".to_string(), NpyArray::f32(&[nf, nj, 3], clip.positions.iter().flatten().copied().collect())),
            ("body_features".to_string(), NpyArray::f32(&[nf, unigesture_motion::body_dim(nj)], b.to_features())),
        ];
        if let Some(f) = &clip.face {
            a.push(("face_fps".to_string(), NpyArray::f32(&[], vec![f.fps])));
            a.push(("face_names".to_string(), NpyArray::strings(f.names.clone())));
            a.push(("face_weights".to_string(), NpyArray::f32(&[f.frames(), f.names.len()], f.weights.clone())));
        }
        a
    }
}

/// Write every selected output of `anim` into `out_dir` (created if needed) and return the
/// paths written, in this order:
///
/// | file | content |
/// |---|---|
/// | `stem.bvh` | the motion on the template's hierarchy ([`BodyMotion::to_bvh`], root x/z + origin) |
/// | `stem_face.json` | BEAT face JSON ([`unigesture_face::write_beat_json`]) |
/// | `stem_arkit.csv` | Live Link Face CSV with head yaw/pitch/roll from the Head joint |
/// | `stem.glb` | glTF 2.0 ([`crate::glb`]) |
/// | `stem.npz` | `fps` (), `joint_names` (J,), `parents` (J,) int32 (-1 root), `offsets` (J,3), `root` (F,3), `origin_xz` (2,), `rotations` (F,J,3,3), `quaternions_xyzw` (F,J,4), `positions` (F,J,3), `body_features` (F,3+6J), and with a face `face_fps` (), `face_names` (K,), `face_weights` (Ff,K); float32 |
/// | `stem.html` | the viewer ([`crate::html`]) |
/// | `stem_preview.png` / `.gif` | the preview ([`crate::preview`]) |
/// | `stem_meta.json` | the caller's `meta` object plus `"export"`: frames, fps, duration, joints, face, audio, files |
///
/// Each file is written atomically. Face outputs are skipped when `anim.face` is `None`.
pub fn write_outputs(out_dir: &Path, stem: &str, anim: &Animation<'_>, opts: &OutputOptions) -> Result<Vec<PathBuf>, ExportError> {
    if stem.is_empty() || stem.contains(['/', '\\']) || stem == "." || stem == ".." {
        return Err(ExportError::invalid("output name", format!("'{stem}' is not a plain file stem")));
    }
    let clip = anim.to_clip(opts.units_per_meter)?;
    let mut written = Vec::new();
    let path = |suffix: &str| out_dir.join(format!("{stem}{suffix}"));
    let put = |p: PathBuf, bytes: &[u8], written: &mut Vec<PathBuf>| -> Result<(), ExportError> {
        unigesture_io::write_atomic(&p, bytes)?;
        written.push(p);
        Ok(())
    };
    if opts.bvh {
        let p = path(".bvh");
        let bvh = anim.body.to_bvh(anim.template).map_err(|e| out_err(&p, e))?;
        bvh.write(&p).map_err(|e| out_err(&p, e))?;
        written.push(p);
    }
    if let Some(face) = anim.face {
        if opts.face_json {
            let p = path("_face.json");
            unigesture_face::write_beat_json(&p, face).map_err(|e| out_err(&p, e))?;
            written.push(p);
        }
        if opts.arkit_csv {
            let p = path("_arkit.csv");
            let skel = Skeleton::from_bvh(anim.template);
            // head rotations only where the face and body share the frame count
            let head = anim.head_rotations(&skel).filter(|h| h.len() == face.frames);
            unigesture_face::write_arkit_csv(&p, face, head.as_deref()).map_err(|e| out_err(&p, e))?;
            written.push(p);
        }
    }
    if opts.glb {
        put(path(".glb"), &crate::glb::glb_bytes(&clip)?, &mut written)?;
    }
    if opts.npz {
        put(path(".npz"), &crate::npz::npz_bytes(&anim.npz_arrays(&clip))?, &mut written)?;
    }
    if opts.html {
        let title = opts.title.clone().unwrap_or_else(|| stem.to_string());
        put(path(".html"), &crate::html::html_bytes(&clip, anim.audio, &title)?, &mut written)?;
    }
    match opts.preview {
        Some(PreviewKind::Png) => {
            put(path("_preview.png"), &crate::preview::contact_sheet_png(&clip, &opts.preview_options)?, &mut written)?
        }
        Some(PreviewKind::Gif) => put(path("_preview.gif"), &crate::preview::animated_gif(&clip, &opts.preview_options)?, &mut written)?,
        None => {}
    }
    if opts.meta {
        let p = path("_meta.json");
        let files: Vec<String> =
            written.iter().chain([&p]).filter_map(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
        let export = json!({
            "version": env!("CARGO_PKG_VERSION"),
            "frames": clip.frames(),
            "fps": clip.fps,
            "duration_s": clip.duration_s(),
            "joints": clip.joints(),
            "units_per_meter": clip.units_per_meter,
            "face": clip.face.as_ref().map(|f| json!({"fps": f.fps, "frames": f.frames(), "channels": f.names.len()})),
            "audio": anim.audio.map(|a| json!({"sample_rate": a.sample_rate, "duration_s": a.duration_s()})),
            "files": files,
        });
        let doc = match &anim.meta {
            Value::Object(m) => {
                let mut m = m.clone();
                m.insert("export".into(), export);
                Value::Object(m)
            }
            Value::Null => json!({"export": export}),
            other => json!({"meta": other, "export": export}),
        };
        let text = serde_json::to_string_pretty(&doc).expect("json of plain values");
        put(p, text.as_bytes(), &mut written)?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preview_kind_parses() {
        assert_eq!("png".parse::<PreviewKind>(), Ok(PreviewKind::Png));
        assert_eq!("GIF".parse::<PreviewKind>(), Ok(PreviewKind::Gif));
        assert!("jpeg".parse::<PreviewKind>().unwrap_err().contains("png or gif"));
    }

    #[test]
    fn clip_positions_follow_the_motion_crate() {
        let template = unigesture_motion::beat_bvh();
        let skel = Skeleton::from_bvh(&template);
        let nj = skel.num_joints();
        let rotations = (0..2 * nj).map(|i| unigesture_motion::rotation::axis_rotation(i % 3, 0.1 * i as f64)).collect();
        let body = BodyMotion { fps: 30.0, root: vec![[1.0, 90.0, 2.0], [1.5, 91.0, 2.5]], rotations, joints: nj, origin: [0.0; 2] };
        let anim = Animation { template: &template, body: &body, face: None, audio: None, meta: Value::Null };
        let clip = anim.to_clip(100.0).unwrap();
        let want = body.global_positions(&skel);
        assert_eq!(clip.positions.len(), want.len());
        for (a, b) in clip.positions.iter().zip(&want) {
            assert!((0..3).all(|c| (a[c] as f64 - b[c]).abs() < 1e-4), "{a:?} vs {b:?}");
        }
        assert_eq!(clip.root_translation[1], [1.5, 91.0, 2.5].map(|v: f64| v as f32), "BEAT root offset is zero");
        assert_eq!(clip.end_site_positions.len(), 2 * clip.end_site_parents.len());
        assert!(!clip.end_site_parents.is_empty());
        // quaternions are the same rotations as the matrices
        let m = &body.rotations[nj + 5];
        let [x, y, z, w] = clip.rotations[nj + 5];
        let back = unigesture_motion::rotation::quat_to_mat(&[w as f64, x as f64, y as f64, z as f64]);
        for r in 0..3 {
            for c in 0..3 {
                assert!((back[r][c] - m[r][c]).abs() < 1e-6);
            }
        }
    }
}
