#!/usr/bin/env python3
"""The seeded inputs of scripts/compare-commits.sh, written once and fed to both builds.

usage: make_inputs.py OUT SCENE_DIR

OUT/reflect/   D.npy, N.npy: float32 (n, 3) rays (unit, non-unit, zero, non-finite and hard cases);
               D20k.npy, N20k.npy: their first 20,000 rays;
               D.exr, N.exr (float, one layer each), DN.exr (D float and N half in one file),
               dirnrm.exr (layers "dir" and "nrm"): the first pixels of the same rays, as images
OUT/intersect/ NAME.json: the shapes of every SCENE_DIR/NAME.json (render keys dropped), meshes/ a
               copy of SCENE_DIR/meshes; NAME.rays.npy: float32 (n, 8) rays for that scene
"""
import json
import shutil
import struct
import sys
from pathlib import Path

import numpy as np

SEED = 20261214
REFLECT_RAYS = 200_003  # not a multiple of any chunk the script uses
INTERSECT_RAYS = 50_021
EXR_W, EXR_H = 389, 263


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def hard_cases(rng):
    """Pairs (D, N) that sit on the edges of the formula and of the compact encodings."""
    f = np.float32
    inf, nan = np.inf, np.nan
    special = [0.0, -0.0, 1.0, -1.0, inf, -inf, nan, 1e38, -3e38, 1e-38, 1e-45, -1.4e-45,
               65504.0, 65520.0, 6.1e-5, 5.96e-8, 2.0**-24, 0.5, 1 - 2.0**-24, 1 + 2.0**-23]
    s = np.array(special, np.float64)
    # Every special value in every component of D and of N against a fixed partner.
    base = np.array([0.6, -0.8, 0.0])
    out_d, out_n = [], []
    for comp in range(3):
        for v in s:
            d = base.copy()
            d[comp] = v
            out_d.append(d)
            out_n.append([0.0, 1.0, 0.0])
            n = np.array([0.0, 0.0, 1.0])
            n[comp] = v
            out_d.append(base)
            out_n.append(n)
    # Random pairs of special values everywhere.
    k = 20_000
    out_d += list(rng.choice(s, size=(k, 3)))
    out_n += list(rng.choice(s, size=(k, 3)))
    # Zero vectors, D = +-N, grazing D (D.N tiny), axis-aligned and octahedral fold edges.
    axes = np.vstack([np.eye(3), -np.eye(3)])
    for a in axes:
        for b in axes:
            out_d.append(a)
            out_n.append(b)
    m = 5_000
    n = unit(rng.normal(size=(m, 3)))
    t = np.cross(n, unit(rng.normal(size=(m, 3))))
    t = unit(t)
    eps = 10.0 ** rng.uniform(-12, -1, size=(m, 1)) * rng.choice([-1, 1], size=(m, 1))
    out_d += list(unit(t + eps * n))
    out_n += list(n)
    out_d += list(n)
    out_n += list(n)
    out_d += list(-n)
    out_n += list(n)
    fold = rng.normal(size=(m, 3))
    fold[: m // 3, 2] = 0.0  # the octahedron's equator
    fold[m // 3 : 2 * m // 3, 0] = fold[m // 3 : 2 * m // 3, 1]  # |x| = |y|
    fold[2 * m // 3 :, 1] = 0.0
    out_d += list(unit(fold))
    out_n += list(unit(rng.normal(size=(m, 3))))
    return np.array(out_d, np.float64).astype(f), np.array(out_n, np.float64).astype(f)


def reflect_rays(rng):
    n = REFLECT_RAYS
    hd, hn = hard_cases(rng)
    rest = n - len(hd)
    q = rest // 3
    # Unit D and N (the common case), then non-unit normals and directions of any scale.
    d = [unit(rng.normal(size=(q, 3)))]
    nn = [unit(rng.normal(size=(q, 3)))]
    d.append(unit(rng.normal(size=(q, 3))))
    nn.append(rng.normal(size=(q, 3)) * 10.0 ** rng.uniform(-3, 3, size=(q, 1)))
    r = rest - 2 * q
    d.append(rng.normal(size=(r, 3)) * 10.0 ** rng.uniform(-30, 30, size=(r, 1)))
    nn.append(rng.normal(size=(r, 3)) * 10.0 ** rng.uniform(-30, 30, size=(r, 1)))
    with np.errstate(over="ignore"):
        d = np.vstack(d).astype(np.float32)
        nn = np.vstack(nn).astype(np.float32)
    # Hard cases at the start and spread through the buffer, so that chunk tails meet them.
    dd = np.vstack([d, hd])
    na = np.vstack([nn, hn])
    head = rng.permutation(len(hd))[:2000]
    order = np.concatenate([len(d) + head, rng.permutation(len(dd))])
    order = order[np.sort(np.unique(order, return_index=True)[1])]
    return np.ascontiguousarray(dd[order]), np.ascontiguousarray(na[order])


# --- A minimal OpenEXR writer: single-part scanline, no compression (the file format's own spec).

def _attr(name, type_, data):
    return name.encode() + b"\0" + type_.encode() + b"\0" + struct.pack("<i", len(data)) + data


def write_exr(path, width, height, layers):
    """layers: {layer name: (array (height*width, 3), 'half' | 'float')}, channels <layer>.X/.Y/.Z."""
    channels = []
    for layer, (xyz, kind) in layers.items():
        for c, axis in enumerate("XYZ"):
            dtype = np.float16 if kind == "half" else np.float32
            with np.errstate(over="ignore"):
                plane = xyz[:, c].astype(dtype).reshape(height, width)
            channels.append((f"{layer}.{axis}", 1 if kind == "half" else 2, plane))
    channels.sort(key=lambda ch: ch[0].encode())
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", t, 0, 1, 1) for n, t, _ in channels)
    box = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    header = b"".join([
        _attr("channels", "chlist", chlist + b"\0"),
        _attr("compression", "compression", b"\0"),
        _attr("dataWindow", "box2i", box),
        _attr("displayWindow", "box2i", box),
        _attr("lineOrder", "lineOrder", b"\0"),
        _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        _attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0)),
        _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)),
    ]) + b"\0"
    start = 8 + len(header) + 8 * height
    rows, offsets = [], []
    for y in range(height):
        data = b"".join(plane[y].astype(plane.dtype.newbyteorder("<")).tobytes() for _, _, plane in channels)
        offsets.append(start)
        block = struct.pack("<ii", y, len(data)) + data
        rows.append(block)
        start += len(block)
    with open(path, "wb") as f:
        f.write(struct.pack("<ii", 20000630, 2))
        f.write(header)
        f.write(struct.pack(f"<{height}Q", *offsets))
        f.write(b"".join(rows))


def intersect_inputs(rng, scene_dir, out):
    if (scene_dir / "meshes").is_dir():
        shutil.copytree(scene_dir / "meshes", out / "meshes")
    for path in sorted(scene_dir.glob("*.json")):
        scene = json.loads(path.read_text())
        shapes = [{k: v for k, v in s.items() if k != "material"} for s in scene["shapes"]]
        (out / path.name).write_text(json.dumps({"shapes": shapes}, indent=1) + "\n")
        cam = scene.get("camera", {})
        eye = np.array(cam.get("position", [0, 1, 5]), np.float64)
        at = np.array(cam.get("look_at", [0, 0, 0]), np.float64)
        n = INTERSECT_RAYS
        rays = np.zeros((n, 8), np.float64)
        rays[:, 7] = np.inf
        h = n // 2
        # From the camera towards the scene, then from anywhere in a box in any direction.
        rays[:h, 0:3] = eye
        rays[:h, 3:6] = unit(at - eye + rng.normal(scale=0.6, size=(h, 3)) * np.linalg.norm(at - eye))
        rays[h:, 0:3] = rng.uniform(-4, 4, size=(n - h, 3))
        rays[h:, 3:6] = rng.normal(size=(n - h, 3))
        # Hard cases: unnormalized and axis-aligned directions, origins on the floor plane, finite
        # and empty intervals, zero and non-finite directions.
        k = n // 10
        idx = rng.choice(n, size=(7, k), replace=False)
        rays[idx[0], 3:6] *= 10.0 ** rng.uniform(-3, 3, size=(k, 1))
        rays[idx[1], 3:6] = np.vstack([np.eye(3), -np.eye(3)])[rng.integers(0, 6, size=k)]
        rays[idx[2], 1] = 0.0
        rays[idx[3], 6] = rng.uniform(0, 2, size=k)
        rays[idx[3], 7] = rays[idx[3], 6] + rng.uniform(0, 5, size=k)
        rays[idx[4], 7] = rays[idx[4], 6] - 1.0
        rays[idx[5][: k // 4], 3:6] = 0.0
        rays[idx[5][k // 4 : k // 2], 3] = np.nan
        rays[idx[5][k // 2 :], 0] = np.inf
        rays[idx[6], 3:6] = unit(rays[idx[6], 3:6])
        rays[idx[6], 3 + rng.integers(0, 3, size=k)] = 0.0
        np.save(out / (path.stem + ".rays.npy"), rays.astype(np.float32))


def main():
    out, scene_dir = Path(sys.argv[1]), Path(sys.argv[2])
    rng = np.random.default_rng(SEED)
    (out / "reflect").mkdir(parents=True)
    (out / "intersect").mkdir()
    d, n = reflect_rays(rng)
    np.save(out / "reflect" / "D.npy", d)
    np.save(out / "reflect" / "N.npy", n)
    np.save(out / "reflect" / "D20k.npy", d[:20000])
    np.save(out / "reflect" / "N20k.npy", n[:20000])
    pick = np.concatenate([np.arange(1000), rng.permutation(np.arange(1000, len(d)))])[: EXR_W * EXR_H]
    ed, en = d[pick], n[pick]
    write_exr(out / "reflect" / "D.exr", EXR_W, EXR_H, {"D": (ed, "float")})
    write_exr(out / "reflect" / "N.exr", EXR_W, EXR_H, {"N": (en, "float")})
    write_exr(out / "reflect" / "DN.exr", EXR_W, EXR_H, {"D": (ed, "float"), "N": (en, "half")})
    write_exr(out / "reflect" / "dirnrm.exr", EXR_W, EXR_H, {"dir": (ed, "half"), "nrm": (en, "float")})
    intersect_inputs(rng, scene_dir, out / "intersect")


if __name__ == "__main__":
    main()
