"""Independent reference for unigesture-motion's BVH reader and forward kinematics.

Parses BVH files with the PyPI `bvh` package (0.3) and computes global joint positions
with scipy's Rotation (intrinsic Euler in the file's channel order, degrees), i.e. code
that shares nothing with the Rust implementation. Writes
crates/motion/tests/fixtures/reference_fk.json, read by crates/motion/tests/real_files.rs.

    pip install --target /tmp/pybvh bvh==0.3
    PYTHONPATH=/tmp/pybvh /work/venv-sci/bin/python scripts/motion_fixtures.py
"""
import json
import os
import sys

import numpy as np
from scipy.spatial.transform import Rotation
from bvh import Bvh

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FILES = [
    ("assets/beat_skeleton.bvh", os.path.join(ROOT, "assets/beat_skeleton.bvh"), [0, 1]),
    ("cmu/01_01.bvh", "/usr/share/assimp/models/BVH/01_01.bvh", [0, 1, 500, 2751]),
    ("Boxing_Toes.bvh", "/usr/share/assimp/models/BVH/Boxing_Toes.bvh", [0, 7, 1500, 3068]),
]


def fk(m, frame):
    names = m.get_joints_names()
    glob_r, glob_p = {}, {}
    out = []
    for name in names:
        chans = m.joint_channels(name)
        vals = [float(v) for v in m.frame_joint_channels(frame, name, chans)] if chans else []
        rot_axes = "".join(c[0] for c in chans if c.endswith("rotation"))
        rot_vals = [v for c, v in zip(chans, vals) if c.endswith("rotation")]
        pos = np.zeros(3)
        for c, v in zip(chans, vals):
            if c.endswith("position"):
                pos["XYZ".index(c[0])] = v
        local = Rotation.from_euler(rot_axes.upper(), rot_vals, degrees=True) if rot_axes else Rotation.identity()
        offset = np.array(m.joint_offset(name), dtype=float) + pos
        parent = m.joint_parent(name)
        if parent is None:
            glob_r[name] = local
            glob_p[name] = offset
        else:
            pn = parent.name
            glob_r[name] = glob_r[pn] * local
            glob_p[name] = glob_p[pn] + glob_r[pn].apply(offset)
        out.append(glob_p[name].tolist())
    return out


def main():
    result = []
    for label, path, frames in FILES:
        if not os.path.exists(path):
            print(f"skip {path}: absent", file=sys.stderr)
            continue
        with open(path) as f:
            m = Bvh(f.read())
        names = m.get_joints_names()
        parents = []
        for n in names:
            p = m.joint_parent(n)
            parents.append(None if p is None else names.index(p.name))
        result.append({
            "label": label,
            "path": path,
            "names": names,
            "parents": parents,
            "channels": [m.joint_channels(n) for n in names],
            "offsets": [[float(v) for v in m.joint_offset(n)] for n in names],
            "rows": len(m.frames),
            "declared_frames": m.nframes,
            "frame_time": m.frame_time,
            "frames": {str(fr): fk(m, fr) for fr in frames},
        })
        print(f"{label}: {len(names)} joints, {len(m.frames)} rows", file=sys.stderr)
    out = os.path.join(ROOT, "crates/motion/tests/fixtures/reference_fk.json")
    with open(out, "w") as f:
        json.dump(result, f, indent=None, separators=(",", ":"))
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
