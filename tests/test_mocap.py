"""probseg.mocap: C3D, BVH and AMC/ASF readers and the import into a recordings folder.

Every file is written by the test itself: C3D with ``c3d.Writer`` (the
package's own writer is the reference for the reader), BVH and ASF/AMC by
hand. Forward kinematics is checked against hand-computed positions and
against ``scipy.spatial.transform.Rotation``.
"""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probseg.mocap import (
    find_labels,
    import_files,
    parse_asf,
    parse_bvh,
    read_amc,
    read_bvh,
    read_c3d,
    read_labels,
)
from probseg.mocap.bvh import joint_positions
from probseg.mocap.c3d import c3d_info
from probseg.recordings import load_recordings


# --------------------------------------------------------------------------- #
# C3D
# --------------------------------------------------------------------------- #
def write_c3d(path, labels, xyz, rate=120.0, scale=-1.0, residual=None):
    """Write ``xyz`` (T, M, 3) with ``c3d.Writer``; NaN rows are marked invalid (residual -1)."""
    import c3d

    writer = c3d.Writer(point_rate=rate, point_scale=scale)
    writer.set_point_labels(labels)
    frames = []
    for t in range(xyz.shape[0]):
        p = np.zeros((len(labels), 5), np.float32)
        p[:, :3] = np.nan_to_num(xyz[t], nan=0.0)
        p[:, 3] = 1.0 if residual is None else residual[t]
        p[np.isnan(xyz[t]).any(axis=1), 3] = -1.0
        frames.append((p, np.zeros((0, 0))))
    writer.add_frames(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "wb") as fh:
            writer.write(fh)
    return path


def marker_motion(n=30, m=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None, None]
    return (100.0 * rng.standard_normal((1, m, 3)) + 2.5 * t).astype(np.float32).astype(float)


def test_c3d_positions_rate_and_marker_gap(tmp_path):
    xyz = marker_motion()
    with_gap = xyz.copy()
    with_gap[10:14, 1] = np.nan  # marker 1 drops out for 4 frames
    path = write_c3d(tmp_path / "walk.c3d", ["LASI", "RASI", "LKNE"], with_gap, rate=120.0)
    data, columns, dt = read_c3d(path)
    assert columns == [f"{m}_{a}" for m in ("LASI", "RASI", "LKNE") for a in "xyz"]
    assert dt == pytest.approx(1 / 120.0, rel=1e-12)
    assert data.shape == (30, 9)
    gap = np.isnan(data)
    assert gap[10:14, 3:6].all() and gap.sum() == 12  # exactly the gap, all three axes
    np.testing.assert_array_equal(data[~gap], xyz.reshape(30, 9)[~gap])
    # a subset, in the order asked for
    sub, cols, _ = read_c3d(path, markers=["LKNE", "LASI"])
    assert cols == ["LKNE_x", "LKNE_y", "LKNE_z", "LASI_x", "LASI_y", "LASI_z"]
    np.testing.assert_array_equal(sub, data[:, [6, 7, 8, 0, 1, 2]])
    info = c3d_info(path)
    assert info["n_frames"] == 30 and info["labels"] == ["LASI", "RASI", "LKNE"]


def test_c3d_nan_coordinates_and_integer_format(tmp_path):
    # coordinates that are NaN with a valid residual: the c3d package flags them itself
    xyz = marker_motion(n=8, m=2)
    path = tmp_path / "nan.c3d"
    import c3d

    writer = c3d.Writer(point_rate=100.0)
    writer.set_point_labels(["A", "B"])
    frames = []
    for t in range(8):
        p = np.zeros((2, 5), np.float32)
        p[:, :3] = xyz[t]
        p[:, 3] = 2.0
        if t == 3:
            p[0, :3] = np.nan
        frames.append((p, np.zeros((0, 0))))
    writer.add_frames(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "wb") as fh:
            writer.write(fh)
    data, _, dt = read_c3d(path)
    assert dt == pytest.approx(0.01)
    assert np.isnan(data[3, :3]).all() and np.isnan(data).sum() == 3
    # integer storage with POINT:SCALE 0.5: the reader returns the scaled values
    pos = np.round(marker_motion(n=6, m=2, seed=1) * 2) / 2
    ipath = write_c3d(tmp_path / "int.c3d", ["A", "B"], pos, rate=50.0, scale=0.5)
    idata, _, idt = read_c3d(ipath)
    assert idt == pytest.approx(0.02)
    np.testing.assert_allclose(idata, pos.reshape(6, 6), atol=1e-9)


def test_c3d_subject_prefix_and_errors(tmp_path):
    xyz = marker_motion(n=5, m=2)
    path = write_c3d(tmp_path / "subj.c3d", ["Anna:LASI", "Anna:RASI"], xyz)
    data, cols, _ = read_c3d(path, markers=["RASI"])
    assert cols == ["RASI_x", "RASI_y", "RASI_z"]
    np.testing.assert_array_equal(data, xyz[:, 1])
    with pytest.raises(ValueError, match=r"subj\.c3d.*no marker 'LKNE'.*Anna:LASI.*Anna:RASI"):
        read_c3d(path, markers=["LKNE"])
    # truncated: the header promises more frames than the data hold
    raw = path.read_bytes()
    (tmp_path / "cut.c3d").write_bytes(raw[:-512])
    with pytest.raises(ValueError, match=r"cut\.c3d.*truncated"):
        read_c3d(tmp_path / "cut.c3d")
    (tmp_path / "junk.c3d").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ValueError, match=r"junk\.c3d.*not a readable C3D"):
        read_c3d(tmp_path / "junk.c3d")
    (tmp_path / "tiny.c3d").write_bytes(b"abc")
    with pytest.raises(ValueError, match=r"tiny\.c3d.*not a readable C3D"):
        read_c3d(tmp_path / "tiny.c3d")
    with pytest.raises(FileNotFoundError, match="none.c3d"):
        read_c3d(tmp_path / "none.c3d")


# --------------------------------------------------------------------------- #
# BVH
# --------------------------------------------------------------------------- #
CHAIN_BVH = """HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {root_order}
  JOINT Arm
  {{
    OFFSET 10 0 0
    CHANNELS 3 {arm_order}
    End Site
    {{
      OFFSET 5 0 0
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: 0.0083333333
{rows}
"""


def write_bvh(path, rows, root_order="Zrotation Xrotation Yrotation", arm_order=None):
    arm_order = arm_order or root_order
    text = CHAIN_BVH.format(
        root_order=root_order,
        arm_order=arm_order,
        n=len(rows),
        rows="\n".join(" ".join(repr(float(v)) for v in r) for r in rows),
    )
    path.write_text(text)
    return path


def test_bvh_channels_exact_and_radians(tmp_path):
    rows = [[1, 2, 3, 10, 20, 30, 40, 50, 60], [0, 0, 0, -90.5, 0, 0, 0, 0, 12.25]]
    path = write_bvh(tmp_path / "chain.bvh", rows)
    data, columns, dt = read_bvh(path)
    assert dt == 0.0083333333
    assert columns == [
        "Hips_Xposition",
        "Hips_Yposition",
        "Hips_Zposition",
        "Hips_Zrotation",
        "Hips_Xrotation",
        "Hips_Yrotation",
        "Arm_Zrotation",
        "Arm_Xrotation",
        "Arm_Yrotation",
    ]
    np.testing.assert_array_equal(data, np.array(rows, float))
    arm, cols, _ = read_bvh(path, joints=["Arm"], angle_units="rad")
    assert cols == ["Arm_Zrotation", "Arm_Xrotation", "Arm_Yrotation"]
    np.testing.assert_allclose(arm, np.deg2rad(np.array(rows, float)[:, 6:]), rtol=1e-15)
    # radians leave the root's positions alone
    both, _, _ = read_bvh(path, joints=["Hips"], angle_units="rad")
    np.testing.assert_array_equal(both[:, :3], np.array(rows, float)[:, :3])
    bvh = parse_bvh(path)
    assert [j.name for j in bvh.joints] == ["Hips", "Arm", "Arm_End"]
    assert bvh.joints[1].parent == 0 and bvh.joints[2].end_site


def test_bvh_forward_kinematics_hand_computed(tmp_path):
    # 2-link chain along x: root at (1, 2, 3), link 10 then 5 long
    rows = [
        [1, 2, 3, 0, 0, 0, 0, 0, 0],  # straight: arm at (11, 2, 3), tip at (16, 2, 3)
        [1, 2, 3, 90, 0, 0, 0, 0, 0],  # root turned 90 deg about z: the chain points along +y
        [0, 0, 0, 0, 0, 0, 90, 0, 0],  # only the arm turned: tip at (10, 5, 0)
        [0, 0, 0, 0, 0, 90, 0, 0, 0],  # root about y by 90 deg: x goes to -z
    ]
    path = write_bvh(tmp_path / "chain.bvh", rows)
    data, columns, _ = read_bvh(path, joints=["Hips", "Arm", "Arm_End"], positions=True)
    assert columns[:3] == ["Hips_x", "Hips_y", "Hips_z"] and columns[-1] == "Arm_End_z"
    expected = np.array(
        [
            [[1, 2, 3], [11, 2, 3], [16, 2, 3]],
            [[1, 2, 3], [1, 12, 3], [1, 17, 3]],
            [[0, 0, 0], [10, 0, 0], [10, 5, 0]],
            [[0, 0, 0], [0, 0, -10], [0, 0, -15]],
        ],
        float,
    )
    np.testing.assert_allclose(data.reshape(4, 3, 3), expected, atol=1e-12)


@pytest.mark.parametrize(
    "root_order,arm_order",
    [
        ("Zrotation Xrotation Yrotation", "Zrotation Xrotation Yrotation"),
        ("Yrotation Xrotation Zrotation", "Xrotation Zrotation Yrotation"),
    ],
)
def test_bvh_forward_kinematics_matches_scipy(tmp_path, root_order, arm_order):
    rng = np.random.default_rng(3)
    rows = np.column_stack([rng.normal(0, 5, (6, 3)), rng.uniform(-180, 180, (6, 6))])
    path = write_bvh(tmp_path / "r.bvh", rows.tolist(), root_order, arm_order)
    pos, names = joint_positions(parse_bvh(path), ["Arm", "Arm_End"])
    seq_root = "".join(c[0] for c in root_order.split())  # upper case: intrinsic axes
    seq_arm = "".join(c[0] for c in arm_order.split())
    for f, row in enumerate(rows):
        r_root = Rotation.from_euler(seq_root, row[3:6], degrees=True)
        r_arm = Rotation.from_euler(seq_arm, row[6:9], degrees=True)
        arm = row[:3] + r_root.apply([10.0, 0.0, 0.0])
        tip = arm + (r_root * r_arm).apply([5.0, 0.0, 0.0])
        np.testing.assert_allclose(pos[f], [arm, tip], atol=1e-10)
    assert names == ["Arm", "Arm_End"]


def test_bvh_errors(tmp_path):
    good = write_bvh(tmp_path / "g.bvh", [[0] * 9, [1] * 9])
    with pytest.raises(ValueError, match=r"g\.bvh.*no joint 'Leg'.*Hips.*Arm"):
        read_bvh(good, joints=["Leg"])
    with pytest.raises(ValueError, match=r"g\.bvh.*no joint 'Leg'"):
        read_bvh(good, joints=["Leg"], positions=True)
    with pytest.raises(ValueError, match=r"Arm_End.*no channels"):
        read_bvh(good, joints=["Arm_End"])
    text = good.read_text()
    cases = {
        "truncated": (text.rsplit("\n", 2)[0] + "\n", r"Frames: 2.*1 frame line.*truncated"),
        "short_row": (text.replace("1.0 1.0 1.0 1.0", "1.0 1.0 1.0"), r"line \d+ \(frame 1\)"),
        "channel": (text.replace("Zrotation Xrotation", "Zrotation Qrotation", 1), "Qrotation"),
        "no_motion": (text.split("MOTION")[0], "no MOTION"),
        "braces": (text.replace("End Site", "End Sight"), r"line \d+.*expected 'Site'"),
        "not_bvh": ("hello\n", "not a BVH"),
    }
    for name, (body, pattern) in cases.items():
        p = tmp_path / f"{name}.bvh"
        p.write_text(body)
        with pytest.raises(ValueError, match=pattern) as info:
            read_bvh(p)
        assert p.name in str(info.value)


# --------------------------------------------------------------------------- #
# ASF / AMC
# --------------------------------------------------------------------------- #
ASF_TEXT = """# a tiny skeleton
:version 1.10
:name tiny
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
  written by the test
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lhipjoint
     direction 0.69 -0.65 0.31
     length 2.4
     axis 0 0 0  XYZ
  end
  begin
     id 2
     name lfemur
     direction 0.34 -0.94 0
     length 7.17
     axis 0 0 20  XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 3
     name ltibia
     direction 0.34 -0.94 0
     length 7.6
     axis 0 0 20  XYZ
    dof rx
    limits (-10.0 170.0)
  end
:hierarchy
  begin
    root lhipjoint
    lhipjoint lfemur
    lfemur ltibia
  end
"""

AMC_FRAMES = [
    ([9.5, 17.25, -17.0, -2.0, -7.5, -3.25], [-20.5, 3.5, 7.0], [30.0]),
    ([9.75, 17.5, -17.25, -2.5, -7.25, -3.0], [-21.0, 3.25, 7.5], [31.5]),
    ([10.0, 17.75, -17.5, -3.0, -7.0, -2.75], [-21.5, 3.0, 8.0], [33.0]),
]


def write_asf_amc(folder, frames=AMC_FRAMES, first=1, stem="07_01", header=":DEGREES"):
    asf = folder / "07.asf"
    asf.write_text(ASF_TEXT)
    lines = ["#!OML:ASF 07.asf", ":FULLY-SPECIFIED", header]
    for k, (root, femur, tibia) in enumerate(frames):
        lines.append(str(first + k))
        lines.append("root " + " ".join(map(str, root)))
        lines.append("lfemur " + " ".join(map(str, femur)))
        lines.append("ltibia " + " ".join(map(str, tibia)))
    amc = folder / f"{stem}.amc"
    amc.write_text("\n".join(lines) + "\n")
    return asf, amc


def test_asf_skeleton_parsed(tmp_path):
    asf, _ = write_asf_amc(tmp_path)
    sk = parse_asf(asf)
    assert list(sk.bones) == ["root", "lhipjoint", "lfemur", "ltibia"]
    assert sk.units == {"mass": 1.0, "length": 0.45, "angle": "deg"} and sk.name == "tiny"
    assert sk.bones["root"].dof == ["tx", "ty", "tz", "rx", "ry", "rz"]
    assert sk.bones["lhipjoint"].dof == [] and sk.bones["ltibia"].dof == ["rx"]
    assert sk.bones["lfemur"].limits == [(-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0)]
    np.testing.assert_array_equal(sk.bones["lfemur"].axis, [0, 0, 20])
    assert sk.bones["lfemur"].length == 7.17 and sk.bones["lfemur"].id == 2
    assert sk.parents == {"lhipjoint": "root", "lfemur": "lhipjoint", "ltibia": "lfemur"}


def test_amc_angles_rate_and_units(tmp_path):
    asf, amc = write_asf_amc(tmp_path)
    data, columns, dt = read_amc(amc, asf)
    assert columns == [
        *(f"root_{d}" for d in ("tx", "ty", "tz", "rx", "ry", "rz")),
        "lfemur_rx",
        "lfemur_ry",
        "lfemur_rz",
        "ltibia_rx",
    ]
    expected = np.array([r + f + t for r, f, t in AMC_FRAMES])
    np.testing.assert_array_equal(data, expected)
    assert dt == 1 / 120.0  # the CMU rate by default
    sub, cols, dt60 = read_amc(amc, asf, joints=["ltibia", "root"], rate=60)
    assert cols == ["ltibia_rx", "root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz"]
    np.testing.assert_array_equal(sub, expected[:, [9, 0, 1, 2, 3, 4, 5]])
    assert dt60 == 1 / 60
    rad, _, _ = read_amc(amc, asf, angle_units="rad")
    np.testing.assert_array_equal(rad[:, :3], expected[:, :3])  # translations untouched
    np.testing.assert_allclose(rad[:, 3:], np.deg2rad(expected[:, 3:]), rtol=1e-15)
    # an AMC that says :RADIANS is read in radians, and converted to degrees on request
    _, amc_rad = write_asf_amc(tmp_path, stem="rad", header=":RADIANS")
    deg, _, _ = read_amc(amc_rad, asf, angle_units="deg")
    np.testing.assert_allclose(deg[:, 3:], np.rad2deg(expected[:, 3:]), rtol=1e-15)


def test_amc_errors(tmp_path):
    asf, amc = write_asf_amc(tmp_path)
    with pytest.raises(ValueError, match=r"07_01\.amc.*no bone 'rhumerus'.*lfemur"):
        read_amc(amc, asf, joints=["rhumerus"])
    with pytest.raises(ValueError, match=r"'lhipjoint' has no degrees of freedom"):
        read_amc(amc, asf, joints=["lhipjoint"])
    with pytest.raises(ValueError, match="rate must be a positive"):
        read_amc(amc, asf, rate=0)
    text = amc.read_text()
    cases = {
        "truncated": (text.rsplit("ltibia", 1)[0], r"frame 3 \(the last frame: truncated"),
        "count": (
            text.replace("ltibia 30.0", "ltibia 30.0 1.0"),
            r"line 7 \(frame 1\).*2 value.*need 1",
        ),
        "unknown": (text.replace("ltibia 31.5", "lfoot 31.5"), r"line \d+: bone 'lfoot' is not"),
        "order": (text.replace("\n2\n", "\n5\n"), "frame 5 follows frame 1"),
        "empty": ("# nothing\n", "no frames"),
    }
    for name, (body, pattern) in cases.items():
        p = tmp_path / f"{name}.amc"
        p.write_text(body)
        with pytest.raises(ValueError, match=pattern) as info:
            read_amc(p, asf)
        assert p.name in str(info.value)
    bad_asf = tmp_path / "bad.asf"
    bad_asf.write_text(ASF_TEXT.split(":hierarchy")[0])
    with pytest.raises(ValueError, match=r"bad\.asf.*no :hierarchy"):
        parse_asf(bad_asf)
    bad_asf.write_text(ASF_TEXT.replace("lfemur ltibia", "lfemur lknee"))
    with pytest.raises(ValueError, match=r"bad\.asf: line \d+.*unknown bone 'lknee'"):
        parse_asf(bad_asf)
    bad_asf.write_text(ASF_TEXT.replace("(-10.0 170.0)", ""))
    with pytest.raises(ValueError, match=r"'ltibia' has 1 dof but 0 limits"):
        parse_asf(bad_asf)


# --------------------------------------------------------------------------- #
# labels
# --------------------------------------------------------------------------- #
def test_labels_csv_json_seconds_and_errors(tmp_path):
    rec = tmp_path / "walk.c3d"
    assert find_labels(rec) is None
    csv_path = tmp_path / "walk.segments.csv"
    csv_path.write_text('start,end,label\n# a comment\n0,40,reach\n\n40,100,"lift, left"\n')
    assert find_labels(rec) == csv_path
    assert read_labels(csv_path, 100) == [(0, 40, "reach"), (40, 100, "lift, left")]
    # seconds at 120 Hz: 0.3333 s is sample 40 (nearest), the duration 100 / 120 s is the end
    csv_path.write_text("0,0.3333,reach\n0.3333,0.833333,lift\n")
    assert read_labels(csv_path, 100, dt=1 / 120, units="seconds") == [
        (0, 40, "reach"),
        (40, 100, "lift"),
    ]
    with pytest.raises(ValueError, match=r"walk\.segments\.csv.*last segment ends at 99.*rounded"):
        csv_path.write_text("0,0.3333,reach\n0.3333,0.825,lift\n")
        read_labels(csv_path, 100, dt=1 / 120, units="seconds")
    json_path = tmp_path / "walk.segments.json"
    json_path.write_text(
        '[{"start": 0, "end": 60, "label": "a"}, {"start": 60, "end": 100, "label": "b"}]'
    )
    with pytest.raises(ValueError, match="two label files"):
        find_labels(rec)
    csv_path.unlink()
    assert find_labels(rec) == json_path
    assert read_labels(json_path, 100) == [(0, 60, "a"), (60, 100, "b")]
    with pytest.raises(ValueError, match=r"walk\.segments\.json.*gap between segment 0"):
        json_path.write_text(
            '[{"start": 0, "end": 50, "label": "a"}, {"start": 60, "end": 100, "label": "b"}]'
        )
        read_labels(json_path, 100)
    bad = tmp_path / "bad.csv"
    bad.write_text("0,50\n")
    with pytest.raises(ValueError, match=r"bad\.csv: line 1: expected 3 values"):
        read_labels(bad, 50)
    bad.write_text("0,12.5,a\n")
    with pytest.raises(ValueError, match=r"bad\.csv: line 1 end must be a whole sample index"):
        read_labels(bad, 50)
    with pytest.raises(ValueError, match="need the recording's dt"):
        read_labels(bad, 50, units="seconds")


# --------------------------------------------------------------------------- #
# import: C3D, BVH, AMC into labelled-recordings folders
# --------------------------------------------------------------------------- #
def write_labels(path, n, per=3, labels=("reach", "carry", "place")):
    """Equal segments ``per`` to a recording of ``n`` samples (CSV beside the file)."""
    edges = np.linspace(0, n, per + 1).astype(int)
    rows = [f"{edges[k]},{edges[k + 1]},{labels[k % len(labels)]}" for k in range(per)]
    out = path.with_name(path.stem + ".segments.csv")
    out.write_text("start,end,label\n" + "\n".join(rows) + "\n")
    return out


def smooth_markers(n, m, seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 3 * np.pi, n)[:, None, None]
    amp = rng.uniform(50, 100, (1, m, 3))
    return (amp * np.sin(t + rng.uniform(0, 1, (1, m, 3)))).astype(np.float32).astype(float)


def test_import_c3d_gap_policy_and_compare(tmp_path):
    from benchmarks import compare

    labels = ["LASI", "RASI"]
    files = []
    for k in range(3):
        xyz = smooth_markers(300, 2, seed=k)
        if k == 1:
            xyz[100:104, 1] = np.nan  # 4 frames = 0.04 s at 100 Hz
        path = write_c3d(tmp_path / f"walk_{k}.c3d", labels, xyz, rate=100.0)
        write_labels(path, 300)
        files.append(path)
    # the default policy refuses the gap, naming the file, the column and where it starts
    with pytest.raises(ValueError, match=r"walk_1\.c3d holds missing.*'RASI_x'.*sample 100"):
        import_files(files, tmp_path / "refused")
    assert not (tmp_path / "refused" / "meta.json").exists()
    # a limit below the gap refuses it too
    with pytest.raises(ValueError, match=r"walk_1\.c3d: a gap of .*'RASI_x'.* longer than"):
        import_files(files, tmp_path / "short", nan="interpolate", max_gap_s=0.03)
    out = import_files(files, tmp_path / "walks", nan="interpolate", max_gap_s=0.05)
    rs = load_recordings(out)
    assert rs.names == ["walk_0", "walk_1", "walk_2"] and rs.dt == pytest.approx(0.01)
    assert rs.dof_names == ["LASI_x", "LASI_y", "LASI_z", "RASI_x", "RASI_y", "RASI_z"]
    assert rs.space == "cartesian" and rs["walk_0"].labels == ["reach", "carry", "place"]
    raw, _, _ = read_c3d(files[1])
    got = rs["walk_1"].data
    ok = np.isfinite(raw)
    np.testing.assert_array_equal(got[ok], raw[ok])
    for c in range(3, 6):  # the gap filled on the line between frames 99 and 104
        want = np.interp(np.arange(100, 104), [99, 104], raw[[99, 104], c])
        np.testing.assert_allclose(got[100:104, c], want, rtol=1e-12)
    meta = rs.extra["import"]
    assert meta["filled_samples"] == {"walk_0": 0, "walk_1": 12, "walk_2": 0}
    assert meta["units"] == ["mm"] and meta["format"] == "c3d"
    # benchmarks.compare accepts the folder; equal segments: uniform finds every boundary
    res = tmp_path / "res"
    args = ["--real", str(out), "--segmenters", "uniform", "--out", str(res), "--no-progress"]
    assert compare.main(args) == 0
    with open(res / "compare.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["headline"] == "True"]
    assert len(rows) == 1 and rows[0]["error"] == "" and float(rows[0]["f"]) == 1.0
    assert rows[0]["n_test"] == "3"


def test_import_bvh_channels_and_positions(tmp_path):
    rng = np.random.default_rng(7)
    rows = np.column_stack([rng.normal(0, 5, (90, 3)), rng.uniform(-90, 90, (90, 6))])
    path = write_bvh(tmp_path / "dance.bvh", rows.tolist())
    (tmp_path / "dance.segments.json").write_text(
        '[{"start": 0, "end": 45, "label": "spin"}, {"start": 45, "end": 90, "label": "bow"}]'
    )
    rs = load_recordings(import_files([path], tmp_path / "angles", joints=["Arm"]))
    assert rs.dof_names == ["Arm_Zrotation", "Arm_Xrotation", "Arm_Yrotation"]
    assert rs.space == "joint" and rs.dt == pytest.approx(0.0083333333)
    np.testing.assert_array_equal(rs[0].data, rows[:, 6:])  # exact through the CSV
    assert rs[0].segments == [(0, 45, "spin"), (45, 90, "bow")]
    out = import_files(path, tmp_path / "pos", joints=["Arm_End"], positions=True, group="anna")
    rs = load_recordings(out)
    assert rs.dof_names == ["Arm_End_x", "Arm_End_y", "Arm_End_z"] and rs.space == "cartesian"
    want, _ = joint_positions(parse_bvh(path), ["Arm_End"])
    np.testing.assert_allclose(rs[0].data, want[:, 0], rtol=1e-15, atol=1e-12)
    assert rs[0].group == "anna"


def test_import_amc_with_rate_and_labels_in_seconds(tmp_path):
    asf, amc = write_asf_amc(tmp_path)
    lab = tmp_path / "labels_07_01.csv"
    lab.write_text("0,0.0333,up\n0.0333,0.05,down\n")  # 60 Hz: samples 0-2 and 2-3
    out = import_files(
        [asf, amc],
        tmp_path / "cmu",
        joints=["lfemur"],
        rate=60,
        labels=[lab],
        label_units="seconds",
    )
    rs = load_recordings(out)
    assert rs.dt == pytest.approx(1 / 60) and rs.dof_names == [
        "lfemur_rx",
        "lfemur_ry",
        "lfemur_rz",
    ]
    np.testing.assert_array_equal(rs[0].data, [f for _, f, _ in AMC_FRAMES])
    assert rs[0].segments == [(0, 2, "up"), (2, 3, "down")]
    assert rs.extra["import"]["skeletons"] == [str(asf)]
    # without the ASF among the files it is found beside the AMC (SUBJECT.asf)
    write_labels(amc, 3, per=1)
    rs = load_recordings(import_files([amc], tmp_path / "cmu2", angle_units="rad"))
    assert rs.dt == pytest.approx(1 / 120) and len(rs.dof_names) == 10
    np.testing.assert_allclose(rs[0].data[:, 3:6], np.deg2rad([r[3:] for r, _, _ in AMC_FRAMES]))


def test_import_bad_input(tmp_path):
    xyz = smooth_markers(20, 2, seed=0)
    a = write_c3d(tmp_path / "a.c3d", ["LASI", "RASI"], xyz)
    b = write_c3d(tmp_path / "b.c3d", ["LASI", "LKNE"], xyz)
    for p in (a, b):
        write_labels(p, 20, per=2)
    with pytest.raises(ValueError, match=r"b\.c3d: no marker 'RASI'.*LASI.*LKNE"):
        import_files([a, b], tmp_path / "o1", markers=["LASI", "RASI"])
    with pytest.raises(ValueError, match=r"b\.c3d: its columns differ from those of .*a\.c3d"):
        import_files([a, b], tmp_path / "o2")
    with pytest.raises(ValueError, match=r"a\.c3d: rate 100 Hz was given.*120 Hz"):
        import_files([a], tmp_path / "o3", rate=100)
    with pytest.raises(ValueError, match=r"a\.c3d: a C3D file has markers"):
        import_files([a], tmp_path / "o4", joints=["Hips"])
    with pytest.raises(ValueError, match="max_gap_s bounds the gaps"):
        import_files([a], tmp_path / "o5", max_gap_s=0.1)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(a.read_bytes()[:-512])
    write_labels(cut, 20, per=2)
    with pytest.raises(ValueError, match=r"cut\.c3d: truncated"):
        import_files([cut], tmp_path / "o6")
    bare = write_c3d(tmp_path / "bare.c3d", ["LASI", "RASI"], xyz)
    with pytest.raises(ValueError, match=r"bare\.c3d: no labels: expected bare\.segments\.csv"):
        import_files([bare], tmp_path / "o7")
    sub = tmp_path / "other"
    sub.mkdir()
    twin = write_c3d(sub / "a.c3d", ["LASI", "RASI"], xyz)
    with pytest.raises(ValueError, match="would both be recording 'a'"):
        import_files([a, twin], tmp_path / "o8")
    path = write_bvh(tmp_path / "g.bvh", [[0] * 9] * 4)
    write_labels(path, 4, per=2)
    with pytest.raises(ValueError, match=r"g\.bvh: no joint 'Leg'"):
        import_files([path], tmp_path / "o9", joints=["Leg"])
    with pytest.raises(ValueError, match=r"g\.bvh: markers choose C3D markers"):
        import_files([path], tmp_path / "o10", markers=["LASI"])
    (tmp_path / "x.trc").write_text("")
    with pytest.raises(ValueError, match=r"x\.trc: unsupported file type"):
        import_files([tmp_path / "x.trc"], tmp_path / "o11")
    with pytest.raises(FileNotFoundError, match="nope.c3d"):
        import_files([tmp_path / "nope.c3d"], tmp_path / "o12")
    assert not any((tmp_path / f"o{k}").exists() for k in range(1, 13))
    _, amc = write_asf_amc(sub, stem="solo")  # 07.asf beside, found as the single .asf
    (sub / "07.asf").unlink()
    write_labels(amc, 3, per=1)
    with pytest.raises(ValueError, match=r"solo\.amc: an AMC file needs its ASF"):
        import_files([amc], tmp_path / "o13")


def test_cli_import(tmp_path, capsys):
    from probseg.cli import main

    xyz = smooth_markers(40, 2, seed=3)
    xyz[5:7, 0] = np.nan
    path = write_c3d(tmp_path / "run.c3d", ["LASI", "RASI"], xyz, rate=100.0)
    write_labels(path, 40, per=2)
    out = tmp_path / "rec"
    assert main(["import", str(path), "--out", str(out), "--markers", "LASI"]) == 2
    err = capsys.readouterr().err
    assert "probseg import: error:" in err and "run.c3d" in err and "'LASI_x'" in err
    args = ["import", str(path), "--out", str(out), "--markers", "RASI,LASI"]
    assert main(args + ["--nan", "interpolate", "--max-gap-s", "0.02", "--group", "s1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["recordings"] == 1 and summary["samples"] == 40 and summary["segments"] == 2
    assert summary["columns"][:3] == ["RASI_x", "RASI_y", "RASI_z"]
    assert summary["filled_samples"] == {"run": 6}
    rs = load_recordings(out)
    assert rs[0].group == "s1" and np.isfinite(rs[0].data).all()
    # the folder exists now: a second import is refused unless --overwrite
    assert main(args + ["--nan", "interpolate"]) == 2
    assert "already holds a meta.json" in capsys.readouterr().err
    assert main(args + ["--nan", "interpolate", "--overwrite"]) == 0


def _compare_accepts(folder, res):
    """benchmarks.compare --real runs on the folder; equal segments: uniform finds them all."""
    from benchmarks import compare

    args = ["--real", str(folder), "--segmenters", "uniform", "--out", str(res)]
    assert compare.main(args + ["--no-progress", "--no-report"]) == 0
    with open(res / "compare.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["headline"] == "True"]
    assert len(rows) == 1 and rows[0]["error"] == ""
    return float(rows[0]["f"])


def test_imported_bvh_and_amc_folders_run_in_compare(tmp_path):
    rng = np.random.default_rng(8)
    bvh = []
    for k in range(3):
        rows = np.column_stack([rng.normal(0, 5, (120, 3)), rng.uniform(-90, 90, (120, 6))])
        path = write_bvh(tmp_path / f"dance_{k}.bvh", rows.tolist())
        write_labels(path, 120)
        bvh.append(path)
    folder = import_files(bvh, tmp_path / "bvh", joints=["Arm_End"], positions=True)
    assert _compare_accepts(folder, tmp_path / "res_bvh") == 1.0
    amc = []
    for k in range(3):
        frames = [
            (list(rng.normal(0, 5, 6)), list(rng.normal(0, 30, 3)), [float(rng.normal(30, 5))])
            for _ in range(90)
        ]
        sub = tmp_path / f"s{k}"
        sub.mkdir()
        _, path = write_asf_amc(sub, frames=frames, stem=f"07_0{k + 1}")
        write_labels(path, 90)
        amc.append(path)
    folder = import_files(amc, tmp_path / "amc", joints=["lfemur", "ltibia"])
    assert _compare_accepts(folder, tmp_path / "res_amc") == 1.0
