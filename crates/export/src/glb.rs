//! glTF 2.0 binary (`.glb`) of a [`Clip`]: skeleton, skinned stick-figure mesh, animation and
//! face blendshapes as morph targets.
//!
//! What the file holds (lengths in metres: skeleton units / `units_per_meter`):
//! - one node per joint, named as the joint, children as the skeleton's parents; rest transform
//!   = translation `offset_j` (the root: its frame-0 position), identity rotation;
//! - a skin over all joints; the bind pose is that rest pose, so joint `j`'s inverse bind matrix
//!   is the translation by `-rest_j` (rest_j = sum of offsets along the chain);
//! - a mesh "Body": one box per bone (parent → child at rest), each vertex weighted 1.0 to the
//!   bone's parent joint, on a root-level node skinned by that skin;
//! - if the clip has face curves: a mesh "Face" (a small grid in front of the head joint) with one
//!   morph target per blendshape, named in `mesh.extras.targetNames` (the convention Blender and
//!   three.js read), its node a child of the head joint;
//! - one animation "motion": root translation and every joint's rotation (unit quaternions,
//!   sign-continuous, LINEAR) on `t_f = f / fps`, and the face node's `weights` on its own clock.
//!
//! Written by hand with `serde_json` rather than through `gltf-json`: we emit one fixed, small
//! subset of the format (one buffer, one accessor per view), and `gltf-json`'s typed builders
//! (`Checked`, `Index<T>`, `USize64`) would make that longer without checking more. The checks
//! are independent: the tests validate with the Khronos validator and read back with the `gltf`
//! crate, comparing joint positions with the clip's own forward kinematics.

use serde_json::{json, Value};

use crate::clip::Clip;
use crate::ExportError;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

/// One binary buffer, one buffer view per accessor (so no view ever needs a byte stride).
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.data.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    /// Float accessor of `comps`-component elements, with exact min/max.
    fn floats(&mut self, data: &[f32], comps: usize, target: Option<u32>) -> usize {
        let ty = match comps {
            1 => "SCALAR",
            3 => "VEC3",
            4 => "VEC4",
            16 => "MAT4",
            _ => unreachable!("component count {comps}"),
        };
        let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        let mut acc = json!({"bufferView": view, "componentType": FLOAT, "count": data.len() / comps, "type": ty});
        if comps != 16 {
            let mut min = vec![f32::INFINITY; comps];
            let mut max = vec![f32::NEG_INFINITY; comps];
            for e in data.chunks(comps) {
                for c in 0..comps {
                    min[c] = min[c].min(e[c]);
                    max[c] = max[c].max(e[c]);
                }
            }
            acc["min"] = json!(min);
            acc["max"] = json!(max);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn u16x4(&mut self, data: &[u16]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        self.accessors.push(json!({"bufferView": view, "componentType": UNSIGNED_SHORT, "count": data.len() / 4, "type": "VEC4"}));
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessors.push(json!({"bufferView": view, "componentType": UNSIGNED_INT, "count": data.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    a.map(|x| x * s)
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

/// Append a box from `a` to `b` (half-width `w`) as 6 outward-facing quads.
fn push_box(pos: &mut Vec<[f32; 3]>, idx: &mut Vec<u32>, a: [f32; 3], b: [f32; 3], w: f32) {
    let d = scale(sub(b, a), 1.0 / norm(sub(b, a)));
    let helper = if d[1].abs() < 0.9 { [0.0, 1.0, 0.0] } else { [1.0, 0.0, 0.0] };
    let u = cross(d, helper);
    let u = scale(u, w / norm(u));
    let v = scale(cross(d, u), 1.0 / norm(cross(d, u)) * w);
    let corner = |end: [f32; 3], su: f32, sv: f32| add(end, add(scale(u, su), scale(v, sv)));
    let c = [
        corner(a, -1.0, -1.0),
        corner(a, 1.0, -1.0),
        corner(a, 1.0, 1.0),
        corner(a, -1.0, 1.0),
        corner(b, -1.0, -1.0),
        corner(b, 1.0, -1.0),
        corner(b, 1.0, 1.0),
        corner(b, -1.0, 1.0),
    ];
    let center = scale(add(a, b), 0.5);
    for quad in [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]] {
        let base = pos.len() as u32;
        let q: Vec<[f32; 3]> = quad.iter().map(|&i| c[i]).collect();
        let n = cross(sub(q[1], q[0]), sub(q[2], q[0]));
        let fc = scale(add(add(q[0], q[1]), add(q[2], q[3])), 0.25);
        pos.extend(&q);
        if dot(n, sub(fc, center)) >= 0.0 {
            idx.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        } else {
            idx.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
        }
    }
}

/// The joint the face mesh hangs on: "Head" if present, else a name containing "head", else the last joint.
pub(crate) fn head_joint(names: &[String]) -> usize {
    names
        .iter()
        .position(|n| n == "Head")
        .or_else(|| names.iter().position(|n| n.to_ascii_lowercase().contains("head")))
        .unwrap_or(names.len() - 1)
}

/// Face grid: `GW × GH` vertices, 16 cm × 20 cm, in the head joint's frame, facing +Z.
const GW: usize = 5;
const GH: usize = 6;

fn face_grid() -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    for r in 0..GH {
        for c in 0..GW {
            v.push([-8.0 + 16.0 * c as f32 / (GW - 1) as f32, -4.0 + 20.0 * r as f32 / (GH - 1) as f32, 10.0]);
        }
    }
    v
}

/// Displacement (cm) of each grid vertex for a blendshape, chosen from its ARKit-style name so
/// that jaw, blinks, brows and smiles move the right region; any other name moves one vertex
/// forward so that every target is visible.
fn face_target(name: &str, k: usize) -> Vec<[f32; 3]> {
    let n = name.to_ascii_lowercase();
    let left = n.contains("left") || n.ends_with("_l");
    let right = n.contains("right") || n.ends_with("_r");
    let mut d = vec![[0.0f32; 3]; GW * GH];
    let side_ok = |c: usize| (!left && !right) || (left && c > GW / 2) || (right && c < GW / 2);
    let at = |r: usize, c: usize| r * GW + c;
    if n.contains("jawopen") || n.contains("mouthopen") {
        for c in 0..GW {
            d[at(0, c)] = [0.0, -3.0, 0.0];
            d[at(1, c)] = [0.0, -1.5, 0.0];
        }
    } else if n.contains("blink") || n.contains("eyesquint") {
        for c in [1, GW - 2] {
            if side_ok(c) {
                d[at(GH - 2, c)] = [0.0, -1.5, 0.5];
            }
        }
    } else if n.contains("brow") {
        for c in 0..GW {
            if side_ok(c) {
                d[at(GH - 1, c)] = [0.0, if n.contains("down") { -1.0 } else { 1.5 }, 0.0];
            }
        }
    } else if n.contains("smile") {
        for c in [0, GW - 1] {
            if side_ok(c) {
                d[at(1, c)] = [if c == 0 { -1.0 } else { 1.0 }, 1.5, 0.0];
            }
        }
    } else {
        d[k % (GW * GH)] = [0.0, 0.0, 0.5];
    }
    d
}

/// The `.glb` bytes of `clip` (validated first).
pub fn glb_bytes(clip: &Clip) -> Result<Vec<u8>, ExportError> {
    clip.validate()?;
    let s = 1.0 / clip.units_per_meter;
    let nj = clip.joints();
    let nf = clip.frames();
    let mut bin = Bin { data: Vec::new(), views: Vec::new(), accessors: Vec::new() };

    // Rest pose (metres): root at its frame-0 position, identity rotations.
    let mut rest = vec![[0.0f32; 3]; nj];
    for j in 0..nj {
        rest[j] = match clip.parents[j] {
            None => scale(clip.root_translation[0], s),
            Some(p) => add(rest[p], scale(clip.offsets[j], s)),
        };
    }
    let mut children = vec![Vec::new(); nj];
    for j in 1..nj {
        children[clip.parents[j].expect("validated")].push(j);
    }
    let mut nodes: Vec<Value> = (0..nj)
        .map(|j| {
            let t = if j == 0 { rest[0] } else { scale(clip.offsets[j], s) };
            let mut n = json!({"name": clip.joint_names[j], "translation": t});
            if !children[j].is_empty() {
                n["children"] = json!(children[j]);
            }
            n
        })
        .collect();

    // Body: one box per bone, rigid to the parent joint.
    let mut pos = Vec::new();
    let mut idx = Vec::new();
    let mut joints = Vec::new();
    let height = rest.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max) - rest.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    for j in 1..nj {
        let p = clip.parents[j].expect("validated");
        let len = norm(sub(rest[j], rest[p]));
        if len < 1e-5 {
            continue;
        }
        let before = pos.len();
        push_box(&mut pos, &mut idx, rest[p], rest[j], (0.12 * len).clamp(0.005, 0.025));
        joints.extend(std::iter::repeat_n(p as u16, pos.len() - before));
    }
    if pos.is_empty() {
        // a single-joint (or degenerate) skeleton still gets something to look at
        let w = (0.02 * height).max(0.02);
        push_box(&mut pos, &mut idx, sub(rest[0], [0.0, w, 0.0]), add(rest[0], [0.0, w, 0.0]), w);
        joints.extend(std::iter::repeat_n(0u16, pos.len()));
    }
    let flat: Vec<f32> = pos.iter().flatten().copied().collect();
    let a_pos = bin.floats(&flat, 3, Some(ARRAY_BUFFER));
    let joints4: Vec<u16> = joints.iter().flat_map(|&j| [j, 0, 0, 0]).collect();
    let a_joints = bin.u16x4(&joints4);
    let weights4: Vec<f32> = joints.iter().flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect();
    let a_weights = bin.floats(&weights4, 4, Some(ARRAY_BUFFER));
    let a_idx = bin.indices(&idx);
    let ibm: Vec<f32> =
        rest.iter().flat_map(|r| [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -r[0], -r[1], -r[2], 1.0]).collect();
    let a_ibm = bin.floats(&ibm, 16, None);
    let mut meshes = vec![json!({
        "name": "Body",
        "primitives": [{"attributes": {"POSITION": a_pos, "JOINTS_0": a_joints, "WEIGHTS_0": a_weights}, "indices": a_idx}]
    })];
    nodes.push(json!({"name": "Body", "mesh": 0, "skin": 0}));
    let body_node = nodes.len() - 1;

    // Animation.
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let times: Vec<f32> = (0..nf).map(|f| f as f32 / clip.fps).collect();
    let a_time = bin.floats(&times, 1, None);
    let root_t: Vec<f32> = clip.root_translation.iter().flat_map(|t| scale(*t, s)).collect();
    let a_root = bin.floats(&root_t, 3, None);
    samplers.push(json!({"input": a_time, "output": a_root, "interpolation": "LINEAR"}));
    channels.push(json!({"sampler": 0, "target": {"node": 0, "path": "translation"}}));
    for j in 0..nj {
        let mut prev = [0.0, 0.0, 0.0, 1.0f32];
        let mut q = Vec::with_capacity(nf * 4);
        for f in 0..nf {
            let r0 = clip.rotations[f * nj + j];
            let n = r0.iter().map(|x| x * x).sum::<f32>().sqrt();
            let mut r = r0.map(|x| x / n);
            if r.iter().zip(prev).map(|(a, b)| a * b).sum::<f32>() < 0.0 {
                r = r.map(|x| -x);
            }
            prev = r;
            q.extend(r);
        }
        let a_q = bin.floats(&q, 4, None);
        samplers.push(json!({"input": a_time, "output": a_q, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": j, "path": "rotation"}}));
    }

    // Face: morph targets on a grid in front of the head.
    let mut face_extras = Value::Null;
    if let Some(face) = &clip.face {
        let grid: Vec<[f32; 3]> = face_grid().into_iter().map(|p| scale(p, s)).collect();
        let mut fidx = Vec::new();
        for r in 0..GH - 1 {
            for c in 0..GW - 1 {
                let i = (r * GW + c) as u32;
                let w = GW as u32;
                fidx.extend([i, i + 1, i + w + 1, i, i + w + 1, i + w]);
            }
        }
        let a_fpos = bin.floats(&grid.iter().flatten().copied().collect::<Vec<_>>(), 3, Some(ARRAY_BUFFER));
        let a_fidx = bin.indices(&fidx);
        let targets: Vec<Value> = face
            .names
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let d: Vec<f32> = face_target(name, k).into_iter().flat_map(|p| scale(p, s)).collect();
                json!({"POSITION": bin.floats(&d, 3, Some(ARRAY_BUFFER))})
            })
            .collect();
        meshes.push(json!({
            "name": "Face",
            "primitives": [{"attributes": {"POSITION": a_fpos}, "indices": a_fidx, "targets": targets}],
            "weights": vec![0.0; face.names.len()],
            "extras": {"targetNames": face.names}
        }));
        let head = head_joint(&clip.joint_names);
        nodes.push(json!({"name": "Face", "mesh": 1}));
        let face_node = nodes.len() - 1;
        nodes[head]["children"] = json!(children[head].iter().copied().chain([face_node]).collect::<Vec<_>>());
        let ft: Vec<f32> = (0..face.frames()).map(|f| f as f32 / face.fps).collect();
        let a_ft = bin.floats(&ft, 1, None);
        let a_fw = bin.floats(&face.weights, 1, None);
        samplers.push(json!({"input": a_ft, "output": a_fw, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": face_node, "path": "weights"}}));
        face_extras = json!({"fps": face.fps, "names": face.names, "head_joint": clip.joint_names[head]});
    }

    while !bin.data.len().is_multiple_of(4) {
        bin.data.push(0);
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": concat!("unigesture-export ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"name": "unigesture", "nodes": [0, body_node]}],
        "nodes": nodes,
        "meshes": meshes,
        "skins": [{"name": "Skeleton", "joints": (0..nj).collect::<Vec<_>>(), "inverseBindMatrices": a_ibm, "skeleton": 0}],
        "animations": [{"name": "motion", "samplers": samplers, "channels": channels}],
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [{"byteLength": bin.data.len()}],
        "extras": {"fps": clip.fps, "frames": nf, "source_units_per_meter": clip.units_per_meter, "face": face_extras},
    });
    let mut js = serde_json::to_vec(&doc).expect("json of plain values");
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let total = 12 + 8 + js.len() + 8 + bin.data.len();
    let total32 = u32::try_from(total).map_err(|_| ExportError::invalid("glb", format!("{total} bytes exceed the 4 GiB GLB limit")))?;
    let mut out = Vec::with_capacity(total);
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(total32.to_le_bytes());
    out.extend((js.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(&js);
    out.extend((bin.data.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(&bin.data);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::waving;

    #[test]
    fn header_and_chunks_are_consistent() {
        let b = glb_bytes(&waving(10, false)).unwrap();
        assert_eq!(&b[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize, b.len());
        let jl = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
        assert_eq!(&b[16..20], b"JSON");
        assert_eq!(jl % 4, 0);
        let doc: Value = serde_json::from_slice(&b[20..20 + jl]).unwrap();
        assert_eq!(doc["animations"][0]["channels"].as_array().unwrap().len(), 1 + 9 + 1);
        assert_eq!(&b[20 + jl + 4..20 + jl + 8], b"BIN\0");
    }

    #[test]
    fn every_face_target_moves_something() {
        for (k, n) in
            ["jawOpen", "eyeBlinkLeft", "eyeBlink_R", "browDownLeft", "mouthSmileRight", "cheekPuff", "tongueOut"].iter().enumerate()
        {
            assert!(face_target(n, k).iter().flatten().any(|x| *x != 0.0), "{n}");
        }
    }
}
