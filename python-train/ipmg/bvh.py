"""BVH motion capture reader with forward kinematics and a keypoint map (real quadruped mocap
for the PetVAE; the reader itself is generic).

Keypoint map (TOML)::

    up = "y"            # the BVH's up axis: "y" (most files) or "z"; output is z up
    scale = 1.0         # BVH units -> metres (0.01 for centimetres, 0.0254 for inches)
    fps = 30.0          # optional: resample to this rate (default: the file's rate)

    [[keypoint]]
    name = "L_Eye"
    joint = "Head"                # a BVH joint (or End Site as "<parent>_End")
    offset = [0.03, 0.02, 0.05]   # optional, in the joint's local frame, BVH units

Rotations follow the channel order of each joint (intrinsic, ``R = R_c1 R_c2 R_c3`` for
channels ``c1 c2 c3``, degrees), positions ``p_child = p_parent + R_parent_global · (offset +
position channels)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib


class BVHError(ValueError):
    pass


@dataclass
class Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0


@dataclass
class BVH:
    joints: list[Joint]
    frame_time: float
    motion: np.ndarray  # (F, channels) float64

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(name)

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) in BVH units and axes."""
        f = self.frames
        nj = len(self.joints)
        rots = np.zeros((f, nj, 3, 3))
        pos = np.zeros((f, nj, 3))
        for i, j in enumerate(self.joints):
            local_r = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
            local_t = np.broadcast_to(j.offset, (f, 3)).copy()
            for c, name in enumerate(j.channels):
                v = self.motion[:, j.channel_start + c]
                kind, axis = name[1:], name[0].lower()
                if kind == "position":
                    local_t[:, "xyz".index(axis)] += v
                else:
                    local_r = local_r @ _axis_rot(axis, np.deg2rad(v))
            if j.parent < 0:
                rots[:, i] = local_r
                pos[:, i] = local_t
            else:
                pr = rots[:, j.parent]
                rots[:, i] = pr @ local_r
                pos[:, i] = pos[:, j.parent] + np.einsum("fij,fj->fi", pr, local_t)
        return rots, pos


def _axis_rot(axis: str, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == "x":
        m = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "y":
        m = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        m = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.stack([np.stack(r, -1) for r in m], -2)


def load_bvh(path: str | Path) -> BVH:
    """Parse a BVH file (HIERARCHY + MOTION). End Sites become joints named ``<parent>_End``."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise BVHError(f"{path}: cannot read: {e}") from e
    tok = text.split()
    i = 0
    joints: list[Joint] = []
    stack: list[int] = []
    nch = 0

    def need(k: int) -> None:
        if i + k > len(tok):
            raise BVHError(f"{path}: unexpected end of file in HIERARCHY; the file is truncated")

    if not tok or tok[0] != "HIERARCHY":
        raise BVHError(f"{path}: does not start with HIERARCHY; not a BVH file")
    i = 1
    pending_end = False
    while i < len(tok) and tok[i] != "MOTION":
        t = tok[i]
        if t in ("ROOT", "JOINT"):
            need(2)
            joints.append(Joint(tok[i + 1], stack[-1] if stack else -1, np.zeros(3)))
            i += 2
        elif t == "End":
            need(2)
            parent = stack[-1]
            joints.append(Joint(joints[parent].name + "_End", parent, np.zeros(3)))
            pending_end = True
            i += 2
        elif t == "{":
            stack.append(len(joints) - 1)
            i += 1
        elif t == "}":
            if not stack:
                raise BVHError(f"{path}: unbalanced braces in HIERARCHY")
            stack.pop()
            i += 1
        elif t == "OFFSET":
            need(4)
            try:
                joints[stack[-1]].offset = np.array([float(x) for x in tok[i + 1 : i + 4]])
            except ValueError as e:
                raise BVHError(f"{path}: OFFSET of joint {joints[stack[-1]].name}: {e}") from e
            i += 4
        elif t == "CHANNELS":
            need(2)
            n = int(tok[i + 1])
            need(2 + n)
            j = joints[stack[-1]]
            j.channels = tok[i + 2 : i + 2 + n]
            bad = [
                c
                for c in j.channels
                if c
                not in (
                    "Xposition",
                    "Yposition",
                    "Zposition",
                    "Xrotation",
                    "Yrotation",
                    "Zrotation",
                )
            ]
            if bad:
                raise BVHError(f"{path}: joint {j.name}: unknown channel(s) {bad}")
            j.channel_start = nch
            nch += n
            i += 2 + n
        else:
            raise BVHError(f"{path}: unexpected token {t!r} in HIERARCHY")
    del pending_end
    if i >= len(tok):
        raise BVHError(f"{path}: no MOTION section")
    try:
        if tok[i + 1] != "Frames:" or tok[i + 3] != "Frame" or tok[i + 4] != "Time:":
            raise BVHError(f"{path}: MOTION must be followed by `Frames: N` and `Frame Time: T`")
        frames = int(tok[i + 2])
        ft = float(tok[i + 5])
        vals = np.array(tok[i + 6 :], dtype=np.float64)
    except (IndexError, ValueError) as e:
        raise BVHError(f"{path}: bad MOTION header or values: {e}") from e
    if ft <= 0:
        raise BVHError(f"{path}: Frame Time {ft} must be positive")
    if vals.size != frames * nch:
        raise BVHError(
            f"{path}: MOTION has {vals.size} values, expected {frames} frames x {nch} channels = {frames * nch}"
        )
    return BVH(joints, ft, vals.reshape(frames, nch))


@dataclass
class KeypointMap:
    names: list[str]
    joints: list[str]
    offsets: np.ndarray  # (K, 3) BVH units, joint-local
    up: str = "y"
    scale: float = 1.0
    fps: float | None = None


def read_keypoint_map(path: str | Path) -> KeypointMap:
    path = Path(path)
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise BVHError(f"{path}: cannot read keypoint map: {e}") from e
    kps = d.get("keypoint")
    if not kps:
        raise BVHError(
            f"{path}: no [[keypoint]] entries; add name, joint and optional offset per keypoint"
        )
    up = d.get("up", "y")
    if up not in ("y", "z"):
        raise BVHError(f'{path}: `up` must be "y" or "z", got {up!r}')
    offs = []
    for k, e in enumerate(kps):
        if "name" not in e or "joint" not in e:
            raise BVHError(f"{path}: keypoint {k}: needs `name` and `joint`")
        o = e.get("offset", [0.0, 0.0, 0.0])
        if len(o) != 3:
            raise BVHError(f"{path}: keypoint {e['name']}: `offset` must have 3 numbers")
        offs.append([float(x) for x in o])
    return KeypointMap(
        [e["name"] for e in kps],
        [e["joint"] for e in kps],
        np.array(offs),
        up,
        float(d.get("scale", 1.0)),
        d.get("fps"),
    )


def load_keypoints(
    bvh_path: str | Path, map_path: str | Path
) -> tuple[np.ndarray, float, list[str]]:
    """Keypoints (F, K, 3) in metres, z up, at the map's ``fps`` (or the file's), plus fps and
    names."""
    b = load_bvh(bvh_path)
    km = read_keypoint_map(map_path)
    rots, pos = b.global_transforms()
    idx = []
    for n, j in zip(km.names, km.joints):
        try:
            idx.append(b.index(j))
        except KeyError:
            raise BVHError(f"{map_path}: keypoint {n}: joint {j!r} is not in {bvh_path}") from None
    idx_a = np.array(idx)
    kp = pos[:, idx_a] + np.einsum("fkij,kj->fki", rots[:, idx_a], km.offsets)
    kp = kp * km.scale
    if km.up == "y":
        # y up -> z up, right-handed: (x, y, z) -> (x, -z, y)
        kp = np.stack([kp[..., 0], -kp[..., 2], kp[..., 1]], -1)
    fps = b.fps
    if km.fps is not None and not math.isclose(km.fps, fps, rel_tol=1e-6):
        from .features import resample_motion

        kp = resample_motion(kp, fps, float(km.fps))
        fps = float(km.fps)
    return kp.astype(np.float32), fps, km.names
