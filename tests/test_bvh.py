"""BVH reading and writing on real and synthetic files, forward kinematics, layers, bad input.

Reference results come from code written here (a plain token split, scipy Rotation objects in a
per-frame, per-joint loop), never from mlmg's own FK or quaternion helpers, so a shared mistake
cannot hide itself.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import mlmg
from mlmg.errors import BVHError
from mlmg.motion import quat
from mlmg.motion._motion_parse import scan_motion
from mlmg.motion.bvh import format_bvh, parse_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Layer, Skeleton, forward_kinematics, guess_layers

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "data" / "bandai-namco-1"
SHARED = ROOT.parent / "shared" / "data" / "bandai-namco-1" / "data"
BANDAI_LAYERS = [
    ("Full-Body", "joint_Root"),
    ("Upper-Body", "Spine"),
    ("Left-Arm", "Shoulder_L"),
    ("Right-Arm", "Shoulder_R"),
]
POSITION_NAMES = ("Xposition", "Yposition", "Zposition")


def _bvh_paths(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.bvh")) if folder.is_dir() else []


@pytest.fixture(scope="module")
def bundled_clips() -> list[Clip]:
    paths = _bvh_paths(BUNDLED)
    if not paths:
        pytest.skip(f"no bundled clips under {BUNDLED}")
    return mlmg.load_bvhs(paths)


@pytest.fixture(scope="module")
def shared_clips() -> list[Clip]:
    paths = _bvh_paths(SHARED)
    if not paths:
        pytest.skip(f"no Bandai-Namco data under {SHARED}")
    return mlmg.load_bvhs(paths)


def _bandai_paths() -> list[Path]:
    """The bundled sample if it is there, else the shared set (skips the test if neither is)."""
    paths = _bvh_paths(BUNDLED) or _bvh_paths(SHARED)
    if not paths:
        pytest.skip("no Bandai-Namco clip available")
    return paths


@pytest.fixture(scope="module")
def bandai_clip() -> Clip:
    """One Bandai walk: its first frame has the head above the hands."""
    paths = _bandai_paths()
    return mlmg.load_bvh(([p for p in paths if "_walk_" in p.name] or paths)[0])


@pytest.fixture(scope="module")
def a_few_bandai_clips() -> list[Clip]:
    paths = _bandai_paths()
    return [mlmg.load_bvh(p) for p in paths[:: max(len(paths) // 3, 1)]]


# --- independent references ---------------------------------------------------------------------


def reference_positions(
    names: list[str], parents: list[int], offsets: np.ndarray, channels: list[tuple[str, ...]],
    table: np.ndarray, frames: range, add_offsets: bool = False,
) -> np.ndarray:
    """World joint positions (len(frames), J, 3) by a plain loop with one scipy Rotation per joint.

    Position channels replace the joint's OFFSET; ``add_offsets`` adds them instead, the common
    mistake the head-height test must be able to tell apart.
    """
    out = np.zeros((len(frames), len(names), 3))
    for k, frame in enumerate(frames):
        world: list[Rotation] = []
        column = 0
        for j in range(len(names)):
            values = dict(zip(channels[j], table[frame, column : column + len(channels[j])], strict=True))
            column += len(channels[j])
            local = np.array(offsets[j], dtype=float)
            for axis, chan in enumerate(POSITION_NAMES):
                if chan in values:
                    local[axis] = local[axis] + values[chan] if add_offsets else values[chan]
            rot_chans = [c for c in channels[j] if c.endswith("rotation")]
            if rot_chans:
                order = "".join(c[0] for c in rot_chans)
                rotation = Rotation.from_euler(order, [values[c] for c in rot_chans], degrees=True)
            else:
                rotation = Rotation.identity()
            if parents[j] < 0:
                world.append(rotation)
                out[k, j] = local
            else:
                world.append(world[parents[j]] * rotation)
                out[k, j] = out[k, parents[j]] + world[parents[j]].apply(local)
    return out


def skeleton_reference_positions(clip: Clip, frames: range, add_offsets: bool = False) -> np.ndarray:
    sk = clip.skeleton
    return reference_positions(list(sk.names), sk.parents.tolist(), sk.offsets, list(sk.channels),
                               clip.channel_values, frames, add_offsets)


def rotation_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians between two arrays of (x, y, z, w) quaternions, whatever their sign."""
    return (Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))).magnitude()


def assert_same_skeleton(a: Skeleton, b: Skeleton) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_allclose(a.offsets, b.offsets, rtol=1e-12, atol=0)
    assert a.channels == b.channels
    assert [a.rotation_order(j) for j in range(a.n_joints)] == [
        b.rotation_order(j) for j in range(b.n_joints)
    ]
    assert a.end_sites == b.end_sites


def assert_round_trips(clip: Clip) -> None:
    """Writing the clip and reading it back gives the same skeleton and channel values."""
    back = parse_bvh(format_bvh(clip).encode(), f"{clip.name}.bvh")
    assert_same_skeleton(clip.skeleton, back.skeleton)
    np.testing.assert_allclose(back.channel_values, clip.channel_values, rtol=1e-6, atol=0, err_msg=clip.name)
    assert back.fps == pytest.approx(clip.fps, rel=1e-9)


def assert_round_trips_through_quaternions(clip: Clip) -> None:
    """Written from its rotations (no channel table), the clip keeps its rotations and its FK."""
    posed = dataclasses.replace(clip, channel_values=None)
    back = parse_bvh(format_bvh(posed).encode(), f"{clip.name}.bvh")
    assert_same_skeleton(clip.skeleton, back.skeleton)
    assert rotation_angles(clip.rotations, back.rotations).max() < 1e-9, clip.name
    np.testing.assert_allclose(back.positions(), clip.positions(), rtol=0, atol=1e-6, err_msg=clip.name)


# --- the synthetic classic file ------------------------------------------------------------------

Vec3 = tuple[float, float, float]
# name, parent, offset, channels, End Site offset (or None)
CLASSIC: list[tuple[str, int, Vec3, tuple[str, ...], Vec3 | None]] = [
    ("Hips", -1, (0.0, 90.0, 0.0),
     ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"), None),
    ("Spine", 0, (0.0, 10.0, -0.5), ("Yrotation", "Xrotation", "Zrotation"), None),
    ("Neck", 1, (0.0, 25.0, 1.0), ("Xrotation", "Zrotation", "Yrotation"), None),
    ("Head", 2, (0.0, 8.0, 0.0), ("Zrotation", "Xrotation"), (0.0, 15.0, 0.0)),
    ("LeftShoulder", 1, (9.0, 20.0, 0.0),
     ("Zposition", "Xposition", "Yposition", "Yrotation", "Zrotation", "Xrotation"), None),
    ("LeftArm", 4, (14.0, 0.0, 0.0), ("Xrotation", "Yrotation", "Zrotation"), None),
    ("LeftHand", 5, (25.0, 0.0, 0.0), ("Zrotation", "Yrotation", "Xrotation"), (8.0, 0.0, 0.0)),
    ("RightShoulder", 1, (-9.0, 20.0, 0.0), ("Yrotation", "Zrotation", "Xrotation"), None),
    ("RightArm", 7, (-14.0, 0.0, 0.0), ("Yrotation", "Xrotation", "Zrotation"), (-25.0, 0.0, 0.0)),
    ("LeftUpLeg", 0, (9.0, -5.0, 0.0), ("Xrotation", "Zrotation", "Yrotation"), None),
    ("LeftLeg", 9, (0.0, -42.0, 0.0), ("Yrotation", "Xrotation", "Zrotation"), (0.0, -40.0, 3.0)),
    ("RightUpLeg", 0, (-9.0, -5.0, 0.0), ("Zrotation", "Yrotation", "Xrotation"), None),
    ("RightLeg", 11, (0.0, -42.0, 0.0), ("Xrotation", "Yrotation", "Zrotation"), (0.0, -40.0, 3.0)),
]
CLASSIC_FRAMES = 3
CLASSIC_FORMATS = ("{:.6e}", "{:+.4f}", "{:.5E}", "{!r}", "{:g}")


def classic_values() -> np.ndarray:
    """Frame values for CLASSIC: positions near the rest offsets, angles over the whole circle."""
    rng = np.random.default_rng(7)
    rows = []
    for _ in range(CLASSIC_FRAMES):
        row = []
        for _, _, offset, chans, _ in CLASSIC:
            for chan in chans:
                if chan in POSITION_NAMES:
                    row.append(offset[POSITION_NAMES.index(chan)] + rng.uniform(-3, 3))
                else:
                    row.append(rng.uniform(-175, 175))
        rows.append(row)
    return np.array(rows)


def classic_text(values: np.ndarray) -> str:
    """CLASSIC as BVH text with tabs, CRLF, odd header spacing and mixed number notations."""
    lines = ["HIERARCHY"]

    def write(j: int, depth: int) -> None:
        name, parent, offset, chans, end = CLASSIC[j]
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'}\t{name}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET\t{offset[0]:.4f}  {offset[1]:.4f}\t{offset[2]:.4f}")
        lines.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}")
        for child, spec in enumerate(CLASSIC):
            if spec[1] == j:
                write(child, depth + 1)
        if end is not None:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {end[0]} {end[1]} {end[2]}",
                          f"{pad}\t}}"])
        lines.append(pad + "}")

    write(0, 0)
    lines += ["MOTION", f"Frames:\t {len(values)}", "Frame  Time:0.04"]
    for row in values.tolist():
        tokens = [CLASSIC_FORMATS[i % len(CLASSIC_FORMATS)].format(v) for i, v in enumerate(row)]
        lines.append(" ".join(tokens[:5]) + "\t" + "\t ".join(tokens[5:]) + " ")
    return "\r\n".join(lines) + "\r\n"


@pytest.fixture(scope="module")
def classic() -> tuple[str, np.ndarray, Clip]:
    """The text, the numbers in its frame lines (read by a plain split) and the parsed clip."""
    text = classic_text(classic_values())
    body = text.split("Frame  Time:0.04\r\n")[1]
    values = np.array([float(t) for t in body.split()]).reshape(CLASSIC_FRAMES, -1)
    return text, values, parse_bvh(text.encode(), "classic.bvh")


def classic_reference(values: np.ndarray) -> np.ndarray:
    return reference_positions([s[0] for s in CLASSIC], [s[1] for s in CLASSIC],
                               np.array([s[2] for s in CLASSIC]), [s[3] for s in CLASSIC],
                               values, range(len(values)))


def test_classic_file_is_read_as_written(classic: tuple[str, np.ndarray, Clip]) -> None:
    text, values, clip = classic
    sk = clip.skeleton
    assert sk.names == tuple(s[0] for s in CLASSIC)
    assert sk.parents.tolist() == [s[1] for s in CLASSIC]
    np.testing.assert_allclose(sk.offsets, [s[2] for s in CLASSIC], rtol=0, atol=0)
    assert sk.channels == tuple(s[3] for s in CLASSIC)
    assert [sk.rotation_order(j) for j in range(sk.n_joints)] == [
        "XYZ", "YXZ", "XZY", "ZX", "YZX", "XYZ", "ZYX", "YZX", "YXZ", "XZY", "YXZ", "ZYX", "XYZ"
    ]
    assert sk.end_sites[sk.index("Head")] == ((0.0, 15.0, 0.0),)
    assert sk.end_sites[sk.index("Spine")] == ()
    assert clip.n_frames == CLASSIC_FRAMES
    assert clip.fps == pytest.approx(25.0)
    assert "\t" in text and "\r\n" in text and re.search(r"\de\+", text) and re.search(r"\dE[+-]", text)
    # 17-digit tokens ('{!r}') may come out one ulp away; up to 15 digits they are exact.
    np.testing.assert_allclose(clip.channel_values, values, rtol=5e-16, atol=0)
    # Position channels in the order Z X Y replace the shoulder's offset axis by axis.
    shoulder = sk.index("LeftShoulder")
    np.testing.assert_array_equal(clip.translations[:, shoulder], clip.channel_values[:, [15, 16, 14]])
    np.testing.assert_array_equal(clip.translations[:, sk.index("Head")], np.tile([0.0, 8.0, 0.0], (3, 1)))


def test_classic_fk_matches_scipy_loop(classic: tuple[str, np.ndarray, Clip]) -> None:
    _, values, clip = classic
    np.testing.assert_allclose(clip.positions(), classic_reference(values), rtol=0, atol=1e-9)


def test_classic_round_trips(classic: tuple[str, np.ndarray, Clip], tmp_path: Path) -> None:
    _, _, clip = classic
    assert_round_trips(clip)
    assert_round_trips_through_quaternions(clip)
    mlmg.save_bvh(clip, tmp_path / "classic.bvh")
    back = mlmg.load_bvh(tmp_path / "classic.bvh")
    assert back.name == "classic" and back.source == str(tmp_path / "classic.bvh")
    # The writer keeps 15 significant digits: the 17-digit tokens of the file move by ~1e-15.
    np.testing.assert_allclose(back.channel_values, clip.channel_values, rtol=1e-14, atol=0)
    assert list(tmp_path.iterdir()) == [tmp_path / "classic.bvh"]  # no temporary file left behind


def test_classic_layers(classic: tuple[str, np.ndarray, Clip]) -> None:
    sk = classic[2].skeleton
    assert guess_layers(sk) == [
        ("Full-Body", "Hips"), ("Upper-Body", "Spine"), ("Left-Arm", "LeftShoulder"),
        ("Right-Arm", "RightShoulder"),
    ]
    full, upper = Layer.from_root(sk, "Full-Body", "Hips"), Layer.from_root(sk, "Upper-Body", "Spine")
    left = Layer.from_root(sk, "Left-Arm", "LeftShoulder")
    right = Layer.from_root(sk, "Right-Arm", "RightShoulder")
    assert [sk.names[j] for j in left.joints] == ["LeftShoulder", "LeftArm", "LeftHand"]
    assert full.contains(upper) and upper.contains(left) and full.contains(right) and left.contains(left)
    assert not left.contains(upper) and not left.contains(right) and not upper.contains(full)
    torso = Layer.from_root(sk, "Torso", "Spine", exclude=["LeftShoulder", "RightShoulder"])
    assert [sk.names[j] for j in torso.joints] == ["Spine", "Neck", "Head"]
    assert upper.contains(torso) and not torso.contains(left) and not torso.overlaps(left)


def test_two_rotation_channels_are_written_back_from_quaternions() -> None:
    """Beyond 90 degrees on the second axis, the Euler solution with a zero third angle is kept."""
    sk = Skeleton(names=("Root",), parents=np.array([-1]), offsets=np.zeros((1, 3)),
                  channels=(("Zrotation", "Xrotation"),))
    degrees = np.array([[30.0, 120.0], [-150.0, -100.0], [10.0, 20.0], [179.0, 91.0]])
    rotations = Rotation.from_euler("ZX", degrees, degrees=True).as_quat()[:, None]
    clip = Clip(sk, rotations, np.zeros((4, 1, 3)), fps=30.0)
    back = parse_bvh(format_bvh(clip).encode(), "zx.bvh")
    assert rotation_angles(back.rotations, rotations).max() < 1e-12


# --- real data ------------------------------------------------------------------------------------


def test_bundled_clips_round_trip(bundled_clips: list[Clip]) -> None:
    for clip in bundled_clips:
        assert_round_trips(clip)
        assert_round_trips_through_quaternions(clip)


def every_nth_frame(clip: Clip, n: int) -> Clip:
    """A clip of every n-th frame of ``clip`` (its channel table too): the same range of poses in
    fewer frames."""
    values = None if clip.channel_values is None else clip.channel_values[::n]
    return dataclasses.replace(clip, rotations=clip.rotations[::n], translations=clip.translations[::n],
                               channel_values=values)


def test_shared_clips_round_trip(shared_clips: list[Clip]) -> None:
    """Every clip of the full set, at every 8th frame (writing text is what costs; the bundled
    clips above round-trip whole)."""
    assert len(shared_clips) == len(_bvh_paths(SHARED))
    for clip in shared_clips:
        part = every_nth_frame(clip, 8)
        assert part.n_frames >= clip.n_frames // 8
        assert_round_trips(part)
        assert_round_trips_through_quaternions(part)


def test_shared_clips_read_as_a_plain_split_reads_and_are_rewritten_token_for_token(
    shared_clips: list[Clip],
) -> None:
    for clip in shared_clips[::10]:
        raw = Path(clip.source).read_bytes()
        body = raw.split(b"Frame Time:")[1].split(b"\n", 1)[1]
        expected = np.array(body.split(), dtype=float).reshape(clip.channel_values.shape)
        np.testing.assert_allclose(clip.channel_values, expected, rtol=1e-15, atol=0, err_msg=clip.name)
        assert format_bvh(clip).encode().split() == raw.split(), clip.name


def test_bandai_fk_matches_scipy_loop(a_few_bandai_clips: list[Clip]) -> None:
    for clip in a_few_bandai_clips:
        frames = range(0, clip.n_frames, 7)
        expected = skeleton_reference_positions(clip, frames)
        np.testing.assert_allclose(clip.positions()[::7], expected, rtol=0, atol=1e-8, err_msg=clip.name)


def test_position_channels_replace_the_offset(bandai_clip: Clip) -> None:
    head = bandai_clip.skeleton.index("Head")
    height = bandai_clip.positions()[:, head, 1]
    assert 120.0 < height.max() < 200.0
    # The test can tell: adding the channels to the offsets instead puts the head far too high.
    added = skeleton_reference_positions(bandai_clip, range(1), add_offsets=True)[0, head, 1]
    assert added > 250.0


def test_bandai_layers(bandai_clip: Clip) -> None:
    sk = bandai_clip.skeleton
    assert guess_layers(sk, bandai_clip.positions()[0]) == BANDAI_LAYERS
    layers = {name: Layer.from_root(sk, name, root) for name, root in BANDAI_LAYERS}
    assert layers["Full-Body"].joints == tuple(range(sk.n_joints))
    assert layers["Upper-Body"].contains(layers["Left-Arm"])
    assert layers["Upper-Body"].contains(layers["Right-Arm"])
    assert not layers["Left-Arm"].contains(layers["Right-Arm"])
    assert not layers["Upper-Body"].contains(layers["Full-Body"])
    right_arm = {sk.names[j] for j in layers["Right-Arm"].joints}
    assert right_arm == {"Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R"}


def test_bandai_layers_from_every_first_frame(shared_clips: list[Clip]) -> None:
    wrong = [c.name for c in shared_clips if guess_layers(c.skeleton, c.positions()[0]) != BANDAI_LAYERS]
    assert not wrong, f"{len(wrong)} clips, e.g. {wrong[0]}"


# --- mlmg.motion.quat against scipy ----------------------------------------------------------------------


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZX", "YZ", "X"])
def test_quat_from_euler_matches_scipy(order: str) -> None:
    degrees = np.random.default_rng(3).uniform(-360, 360, (200, len(order)))
    ours = quat.from_euler(order, degrees)
    assert rotation_angles(ours, Rotation.from_euler(order, degrees, degrees=True).as_quat()).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(ours, axis=-1), 1.0, atol=1e-12)


def test_quat_multiply_and_matrix_match_scipy() -> None:
    rng = np.random.default_rng(4)
    a, b = Rotation.random(300, random_state=rng), Rotation.random(300, random_state=rng)
    product = quat.multiply(a.as_quat().reshape(100, 3, 4), b.as_quat().reshape(100, 3, 4))
    assert rotation_angles(product, (a * b).as_quat()).max() < 1e-12
    np.testing.assert_allclose(quat.to_matrix(a.as_quat()), a.as_matrix(), rtol=0, atol=1e-12)


# --- the number scanner ---------------------------------------------------------------------------

NUMBER_FORMATS = ("{!r}", "{:.6e}", "{:.17g}", "{:.4f}", "{:.9E}", "{:g}")


# Beyond these magnitudes the scanner's powers of ten lose a little more than the ulp allowed here.
ORDINARY_FLOATS = st.floats(allow_nan=False, allow_infinity=False).filter(
    lambda v: v == 0 or 1e-300 < abs(v) < 1e300
)


@settings(max_examples=200, deadline=None)
@given(st.lists(ORDINARY_FLOATS, min_size=1, max_size=20), st.integers(0, len(NUMBER_FORMATS) - 1))
def test_scanner_reads_numbers_as_python_does(values: list[float], fmt: int) -> None:
    tokens = [NUMBER_FORMATS[fmt].format(v) for v in values]
    text = " ".join(tokens[: len(tokens) // 2]) + "\r\n\t" + "  ".join(tokens[len(tokens) // 2 :])
    half, rest = len(tokens) // 2, len(tokens) - len(tokens) // 2
    scan = scan_motion(text.encode(), 2, rest)  # frames of the second line's count
    assert scan.bad_line == -1
    assert scan.filled == (half > 0) + 1 and scan.last_filled == 1
    assert scan.wrong_line == (0 if 0 < half != rest else -1)  # the first line, when its count differs
    np.testing.assert_allclose(scan.values, [float(t) for t in tokens], rtol=5e-16, atol=0)


def test_scanner_special_words() -> None:
    scan = scan_motion(b"nan -inf +Infinity 0e999 -0 1e-400 .5 5.", 1, 8)
    got = scan.values
    assert scan.bad_line == -1 and scan.wrong_line == -1
    assert np.isnan(got[0]) and got[1] == -np.inf and got[2] == np.inf
    assert got[3:].tolist() == [0.0, 0.0, 0.0, 0.5, 5.0] and np.signbit(got[4])
    for bad in (b"1.2.3", b"1e", b"-", b"1,5", b"nanx", b"0x10"):
        assert scan_motion(b"1 " + bad, 1, 2).bad_line == 0, bad


# --- bad input ------------------------------------------------------------------------------------

SMALL = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Chest
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 12 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 5 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
1.5 90 -2 10 20 30 1 2 3 4 5 6
1.6 90 -2 11 21 31 2 3 4 5 6 7
1.7 90 -2 12 22 32 3 4 5 6 7 8
""".replace("\n", "\r\n")


def line_of(text: str, needle: str, occurrence: int = 1) -> int:
    """The 1-based line number of the n-th line containing ``needle``."""
    hits = [n for n, line in enumerate(text.split("\n"), start=1) if needle in line]
    return hits[occurrence - 1]


def last_line(text: str) -> int:
    return len(text.rstrip("\r\n").split("\n"))


def cut_inside_hierarchy(text: str) -> tuple[str, int]:
    cut = text[: text.index("OFFSET 0 12 0") + len("OFFSET 0 12")]
    return cut, last_line(cut)


def cut_inside_motion(text: str) -> tuple[str, int]:
    cut = text[: text.index("1.6 90 -2 11") + len("1.6 90 -2 11")]
    return cut, last_line(cut)


def drop_last_frame(text: str) -> tuple[str, int]:
    cut = text[: text.index("1.7 90")]
    return cut, last_line(cut)


Mutation = Callable[[str], tuple[str, int]]


def replace(old: str, new: str, needle: str | None = None, occurrence: int = 1) -> Mutation:
    """A mutation of SMALL and the line it breaks (the line holding ``needle``, else ``new``)."""

    def mutate(text: str) -> tuple[str, int]:
        assert old in text
        changed = text.replace(old, new, 1)
        return changed, line_of(changed, needle or new, occurrence)

    return mutate


def drop(line: str, where: str) -> Mutation:
    """Remove a line; the error is on the line that then stands in its place (holding ``where``)."""

    def mutate(text: str) -> tuple[str, int]:
        changed = text.replace(line + "\r\n", "", 1)
        assert changed != text
        return changed, line_of(changed, where)

    return mutate


BAD_INPUTS: dict[str, tuple[Mutation, str]] = {
    "truncated in HIERARCHY": (cut_inside_hierarchy, r"file ends inside the HIERARCHY: expected OFFSET z"),
    "truncated in a frame": (cut_inside_motion,
                             r"file is truncated: frame 1, its last line, has only 4 of its 12"),
    "truncated between frames": (drop_last_frame, r"file is truncated: it ends after 2 of the 3 frames"),
    "too few values": (replace("2 3 4 5 6 7", "2 3 4 5 6", "1.6 90"), r"frame 1 has 11 values, expected 12"),
    "too many values": (replace("1 2 3 4 5 6", "1 2 3 4 5 6 0.5"), r"frame 0 has 13 values, expected 12"),
    "NaN": (replace("11 21 31", "11 NaN 31"), r"frame 1: Xrotation of joint 'Hips' is nan"),
    "inf": (replace("5 6 7\r", "5 6 -inf\r", "-inf"), r"frame 1: Yrotation of joint 'Head' is -inf"),
    "overflow": (replace("12 22", "12 1e999"), r"frame 2: Xrotation of joint 'Hips' is inf"),
    "non-numeric token": (replace("11 21 31", "11 2l 31"), r"expected a number, found '2l' \(column 14\)"),
    "unknown channel": (replace("CHANNELS 3 Zrotation Xrotation", "CHANNELS 3 Zrotation Xrotaton"),
                        r"unknown channel 'Xrotaton' on joint 'Chest'; expected one of Xposition"),
    "channel count too high": (replace("CHANNELS 3 Zrotation Xrotation Yrotation\r\n\t\t\tEnd",
                                       "CHANNELS 4 Zrotation Xrotation Yrotation\r\n\t\t\tEnd", "CHANNELS 4"),
                               r"joint 'Head' declares 4 channels but names 3"),
    "zero frames": (replace("Frames: 3", "Frames: 0"), r"the clip has no frames \('Frames: 0'\)"),
    "negative frame time": (replace("Frame Time: 0.0333333", "Frame Time: -0.0333333"),
                            r"'Frame Time:' must be a positive number of seconds, found '-0.0333333'"),
    "zero frame time": (replace("Frame Time: 0.0333333", "Frame Time: 0"),
                        r"'Frame Time:' must be a positive number of seconds, found '0'"),
    "no Frames line": (drop("Frames: 3", "Frame Time"),
                       r"expected 'Frames: N', found 'Frame Time: 0.0333333'"),
    "joint without CHANNELS": (drop("\t\tCHANNELS 3 Zrotation Xrotation Yrotation", "JOINT Head"),
                               r"joint 'Chest' has no CHANNELS line after its OFFSET \(found 'JOINT'\)"),
    "duplicate joint name": (replace("JOINT Head", "JOINT Chest", "JOINT Chest", 2),
                             r"duplicate joint name 'Chest'"),
    "missing MOTION": (lambda t: (t.split("MOTION")[0], last_line(t.split("MOTION")[0])),
                       r"file ends after the HIERARCHY: no MOTION section"),
    "MOTION too early": (replace("\t}\r\n}\r\nMOTION", "\t}\r\nMOTION", "MOTION"),
                         r"'MOTION' comes before the HIERARCHY is complete: expected 'JOINT', 'End Site'"),
    "more frames than declared": (lambda t: (t + "1.8 90 -2 13 23 33 4 5 6 7 8 9\r\n", last_line(t) + 1),
                                  r"4 frame lines, but 'Frames: 3' was declared"),
    "huge Frames count": (lambda t: (t.replace("Frames: 3", "Frames: 999999999999999"), last_line(t)),
                          r"file is truncated: it ends after 3 of the 999999999999999 frames"),
}


def assert_clear_error(error: BVHError, path: Path, line: int | None, pattern: str) -> None:
    message = str(error)
    assert "\n" not in message and "\r" not in message
    assert error.path == str(path) and error.line == line
    where = f"{path}:{line}: " if line is not None else f"{path}: "
    assert message.startswith(where), message
    assert re.search(pattern, message), message


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_reported_with_file_and_line(case: str, tmp_path: Path) -> None:
    mutate, pattern = BAD_INPUTS[case]
    text, line = mutate(SMALL)
    path = tmp_path / "bad.bvh"
    path.write_bytes(text.encode())
    with pytest.raises(BVHError) as info:
        mlmg.load_bvh(path)
    assert_clear_error(info.value, path, line, pattern)


def test_non_utf8_joint_name(tmp_path: Path) -> None:
    path = tmp_path / "latin1.bvh"
    path.write_bytes(SMALL.replace("JOINT Head", "JOINT Tête").encode("latin-1"))
    with pytest.raises(BVHError) as info:
        mlmg.load_bvh(path)
    assert_clear_error(info.value, path, line_of(SMALL, "JOINT Head"),
                       r"b'T\\xeate' is not UTF-8 text \(the HIERARCHY must be UTF-8\)")


def test_small_file_itself_is_fine() -> None:
    clip = parse_bvh(SMALL.encode(), "small.bvh")
    assert clip.n_frames == 3 and clip.skeleton.names == ("Hips", "Chest", "Head")


def test_load_bvhs_names_the_first_joint_that_differs(tmp_path: Path) -> None:
    paths = [tmp_path / f"clip{i}.bvh" for i in range(3)]
    paths[0].write_text(SMALL)
    paths[1].write_text(SMALL)
    paths[2].write_text(SMALL.replace("CHANNELS 3 Zrotation Xrotation Yrotation\r\n\t\t\tEnd",
                                      "CHANNELS 3 Xrotation Yrotation Zrotation\r\n\t\t\tEnd"))
    assert [c.name for c in mlmg.load_bvhs(paths[:2])] == ["clip0", "clip1"]
    with pytest.raises(BVHError) as info:
        mlmg.load_bvhs(paths)
    assert_clear_error(info.value, paths[2], None,
                       rf"differs from the one in {re.escape(str(paths[0]))}: joint 'Head' has channels "
                       r"Zrotation Xrotation Yrotation in one and Xrotation Yrotation Zrotation in the other")
    paths[2].write_text(SMALL.replace("OFFSET 0 12 0", "OFFSET 0 13 0"))
    with pytest.raises(BVHError, match=r"joint 'Head' has offset \[0.0, 12.0, 0.0\]"):
        mlmg.load_bvhs(paths)


def test_bones_that_differ_by_calibration_noise_are_one_skeleton_in_any_unit(tmp_path: Path) -> None:
    """Takes of one figure differ by a fraction of a millimetre: one skeleton, whether the files
    are in centimetres or metres (an absolute tolerance split a metre library in two)."""
    for scale in (1.0, 0.01):
        def scaled(text: str, head: float, scale: float = scale) -> str:
            return text.replace("OFFSET 0 12 0", f"OFFSET 0 {head * scale:.9g} 0")

        paths = [tmp_path / f"a{scale}.bvh", tmp_path / f"b{scale}.bvh", tmp_path / f"c{scale}.bvh"]
        paths[0].write_text(scaled(SMALL, 12.0))
        paths[1].write_text(scaled(SMALL, 12.02))  # 0.2 mm on a 12 cm bone
        paths[2].write_text(scaled(SMALL, 12.6))  # 5 %: another figure
        assert len(mlmg.load_bvhs(paths[:2])) == 2
        with pytest.raises(BVHError, match=r"joint 'Head' has offset"):
            mlmg.load_bvhs([paths[0], paths[2]])


def test_load_bvhs_reports_a_bad_file(tmp_path: Path) -> None:
    paths = [tmp_path / "good.bvh", tmp_path / "bad.bvh"]
    paths[0].write_text(SMALL)
    paths[1].write_text(SMALL.replace("Frames: 3", "Frames: 0"))
    with pytest.raises(BVHError) as info:
        mlmg.load_bvhs(paths)
    assert_clear_error(info.value, paths[1], line_of(SMALL, "Frames:"), r"no frames")


def test_missing_file_is_a_bvh_error(tmp_path: Path) -> None:
    with pytest.raises(BVHError) as info:
        mlmg.load_bvh(tmp_path / "nope.bvh")
    assert_clear_error(info.value, tmp_path / "nope.bvh", None, r"cannot read the file")


def test_forward_kinematics_of_a_few_joints_equals_the_whole(walk_clip):
    """``only=`` computes the joints asked for (and their ancestors) exactly as the full pass."""
    sk = walk_clip.skeleton
    full_rot, full_pos = forward_kinematics(sk, walk_clip.rotations, walk_clip.translations)
    few = [sk.pelvis(), sk.n_joints - 1]
    rot, pos = forward_kinematics(sk, walk_clip.rotations, walk_clip.translations, only=few)
    chain = sorted({a for j in few for a in sk.ancestors(j)})
    np.testing.assert_array_equal(rot[:, chain], full_rot[:, chain])
    np.testing.assert_array_equal(pos[:, chain], full_pos[:, chain])
    others = np.setdiff1d(np.arange(sk.n_joints), chain)
    assert others.size > 0 and np.isnan(pos[:, others]).all()
