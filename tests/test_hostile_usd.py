"""Hostile USD input through the real command line (issue 10): every malformed or extreme
file is exit status 3 (exit 4 for what a USD output cannot hold) with one line naming the
file and the prim, joint or line; no traceback, nothing of usd-core's printed, no output;
and a USD written from a USD character is the same bytes wherever the input sits. Every
USD these tests write passes usd-core's validators."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pxr", reason="usd-core is not installed")
from pxr import Sdf, Usd, UsdSkel  # noqa: E402
from test_hostile_bvh import (  # noqa: E402
    assert_bad_fixtures_refused,
    assert_limits_refuse,
    assert_refused,
    run_cli,
    strokes_file,
)
from test_skinning import key_line_file, write_feature_stage  # noqa: E402
from test_usd import validation_errors  # noqa: E402

from sketchanim.engine.limits import Limits  # noqa: E402
from sketchanim.formats.usd import animation_clip_usd, read_character_usd  # noqa: E402

IDENTITY = "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 1, 0, 1) )"
REST = "uniform matrix4d[] restTransforms = ["
BIND = "uniform matrix4d[] bindTransforms = ["
JOINTS = 'uniform token[] joints = ["Hips", "Hips/Spine", "Hips/Spine/Head"]'
SPINE = "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0.5, 0, 1) )"
BASE = f"""#usda 1.0
(
    defaultPrim = "Char"
    metersPerUnit = 1
    timeCodesPerSecond = 24
    upAxis = "Y"
)

def SkelRoot "Char"
{{
    def Skeleton "Skel" (
        prepend apiSchemas = ["SkelBindingAPI"]
    )
    {{
        {JOINTS}
        {BIND}{IDENTITY}, ( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 1.5, 0, 1) ), ( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 2, 0, 1) )]
        {REST}{IDENTITY}, {SPINE}, {SPINE}]
        rel skel:animationSource = </Char/Skel/Anim>

        def SkelAnimation "Anim"
        {{
            {JOINTS}
            float3[] translations.timeSamples = {{
                0: [(0, 1, 0), (0, 0.5, 0), (0, 0.5, 0)],
                1: [(0, 1.1, 0), (0, 0.5, 0), (0, 0.5, 0)],
            }}
            quatf[] rotations.timeSamples = {{
                0: [(1, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0)],
                1: [(1, 0, 0, 0), (0.9238795, 0, 0, 0.38268343), (1, 0, 0, 0)],
            }}
            half3[] scales.timeSamples = {{
                0: [(1, 1, 1), (1, 1, 1), (1, 1, 1)],
                1: [(1, 1, 1), (1, 1, 1), (1, 1, 1)],
            }}
        }}
    }}
}}
"""  # noqa: E501
SKEL = "Skeleton /Char/Skel"
TRANSLATIONS_1 = "1: [(0, 1.1, 0), (0, 0.5, 0), (0, 0.5, 0)]"


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text
    return text.replace(old, new, 1)


def with_skel_op(op: str) -> str:
    return edit(
        "    {\n        uniform token[] joints",
        f"    {{\n        {op}\n        uniform token[] xformOpOrder = "
        f'["{op.split()[1]}"]\n        uniform token[] joints',
    )


HOSTILE = {
    "restTransforms one short": (
        edit(f"{REST}{IDENTITY}, ", REST),
        f"{SKEL}.restTransforms holds 2 values for its 3 joints",
    ),
    "bindTransforms one short": (
        edit(f"{BIND}{IDENTITY}, ", BIND),
        f"{SKEL}.bindTransforms holds 2 values for its 3 joints",
    ),
    "a joint listed twice": (
        edit(JOINTS, 'uniform token[] joints = ["Hips", "Hips/Spine", "Hips/Spine"]'),
        f"{SKEL}.joints[2] 'Hips/Spine' repeats joints[1]",
    ),
    "a child before its parent": (
        edit(JOINTS, 'uniform token[] joints = ["Hips/Spine", "Hips", "Hips/Spine/Head"]'),
        f"{SKEL}: Joint 0 has mis-ordered parent 1. Joints are expected to be ordered with "
        "parent joints always coming before children.",
    ),
    "an empty joint path": (
        edit(JOINTS, 'uniform token[] joints = ["Hips", "", "Hips/Head"]'),
        f"{SKEL}.joints[1] '' is not a joint path",
    ),
    "a joint path through ..": (
        edit(JOINTS, 'uniform token[] joints = ["Hips", "Hips/../x", "Hips/Spine/Head"]'),
        f"{SKEL}.joints[1] 'Hips/../x' is not a joint path",
    ),
    "joints of ints": (
        edit(JOINTS, "uniform int[] joints = [1, 2, 3]"),
        f"{SKEL}.joints is int[]; UsdSkel makes it token[]",
    ),
    "one token for the joints": (
        edit(JOINTS, 'uniform token joints = "Hips"'),
        f"{SKEL}.joints is token; UsdSkel makes it token[]",
    ),
    "a NaN rest transform": (
        edit(f"{SPINE}]", "( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, nan, 0, 1) )]"),
        f"{SKEL}.restTransforms: joint 'Head': is not finite (NaN or infinity)",
    ),
    "a NaN bind transform beside sound rest transforms": (
        edit("(0, 2, 0, 1) )]", "(0, nan, 0, 1) )]"),
        f"{SKEL}.bindTransforms: joint 'Head': is not finite (NaN or infinity)",
    ),
    "a zero scale in a rest transform": (
        edit(f"{SPINE}]", "( (0, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0.5, 0, 1) )]"),
        f"{SKEL}.restTransforms: joint 'Head': is singular (a zero scale or collapsed axes)",
    ),
    "a rest scale of 1e300": (
        edit(f"{REST}{IDENTITY}", REST + IDENTITY.replace("(1, 0, 0, 0)", "(1e300, 0, 0, 0)")),
        f"{SKEL}.restTransforms: joint 'Hips': scales by more than 1e+09",
    ),
    "a projective rest transform": (
        edit(f"{REST}{IDENTITY}", REST + IDENTITY.replace("(1, 0, 0, 0)", "(1, 0, 0, 5)")),
        f"{SKEL}.restTransforms: joint 'Hips': is not affine",
    ),
    "metersPerUnit 0": (
        edit("metersPerUnit = 1", "metersPerUnit = 0"),
        "its metersPerUnit 0 is not a positive length",
    ),
    "metersPerUnit -1": (
        edit("metersPerUnit = 1", "metersPerUnit = -1"),
        "its metersPerUnit -1 is not a positive length",
    ),
    "upAxis X": (edit('upAxis = "Y"', 'upAxis = "X"'), 'its upAxis \'X\' is neither "Y" nor "Z"'),
    "a Skeleton scaled to zero": (
        with_skel_op("double3 xformOp:scale = (0, 0, 0)"),
        f"{SKEL}: its world transform (its xformOps and its ancestors') is singular "
        "(a zero scale or collapsed axes)",
    ),
    "a Skeleton moved by NaN": (
        with_skel_op("double3 xformOp:translate = (nan, 0, 0)"),
        f"{SKEL}: its world transform (its xformOps and its ancestors') is not finite "
        "(NaN or infinity)",
    ),
    "a byte that is not UTF-8": (
        edit('"Char"', '"Ch\udcffar"'),
        "line 3: byte 0xff is not UTF-8 (a USD text file is UTF-8)",
    ),
    "a prim name with a space": (
        edit('"Skel"', '"Sk el"'),
        "is not a valid USD file: line 11: 'Sk el' is not a valid prim name at "
        "'\"Sk el\" (' in </Char>",
    ),
    "a missing sublayer": (
        edit("    upAxis", "    subLayers = [@./missing.usda@]\n    upAxis"),
        "its sublayer @./missing.usda@ cannot be found",
    ),
    "a reference to /dev/zero": (
        edit('def SkelRoot "Char"\n', 'def SkelRoot "Char" (\n    references = @/dev/zero@\n)\n'),
        "its reference or payload @/dev/zero@ lies outside the character's folder",
    ),
    "a reference out of the character's folder": (
        edit('def SkelRoot "Char"\n', 'def SkelRoot "Char" (\n    references = @../x.usda@\n)\n'),
        "its reference or payload @../x.usda@ lies outside the character's folder",
    ),
    "a reference to itself": (
        edit('def SkelRoot "Char"\n', 'def SkelRoot "Char" (\n    references = @./case.usda@\n)\n'),
        "cannot compose its stage: a composition arc cycles back to a layer it comes from",
    ),
    "value clips out of the character's folder": (
        edit(
            'def SkelRoot "Char"\n',
            'def SkelRoot "Char" (\n    clips = {\n        dictionary default = {\n'
            "            asset[] assetPaths = [@../x.usda@]\n"
            '            string primPath = "/Char"\n        }\n    }\n)\n',
        ),
        "its value clip @../x.usda@ lies outside the character's folder",
    ),
    "no joints": (edit(JOINTS, "uniform token[] joints = []"), f"{SKEL} has no joints"),
}


def character_folder(tmp_path: Path, text: str) -> Path:
    """``text`` as ``char/case.usda`` (a file ``x.usda`` lies outside, beside ``char``)."""
    folder = tmp_path / "char"
    folder.mkdir()
    (tmp_path / "x.usda").write_text('#usda 1.0\ndef Xform "Char"\n{\n}\n')
    path = folder / "case.usda"
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    return path


@pytest.mark.parametrize("text, message", HOSTILE.values(), ids=HOSTILE.keys())
def test_a_hostile_usd_character_is_one_located_line_and_no_output(text, message, tmp_path, capfd):
    character = character_folder(tmp_path, text)
    out = tmp_path / "out.usda"
    assert_refused(run_cli("inspect", character), 3, f"{character}: {message}")
    result = run_cli("convert", strokes_file(tmp_path), "-c", character, "-o", out)
    assert_refused(result, 3, f"{character}: {message}")
    assert not out.exists()
    assert sorted(p.name for p in character.parent.iterdir()) == ["case.usda"]
    assert capfd.readouterr().err == ""  # nothing of usd-core's on the process's stderr


ANIMATION = {
    "translations one short": (
        edit(TRANSLATIONS_1, "1: [(0, 1.1, 0), (0, 0.5, 0)]"),
        "/Char/Skel/Anim.translations at time 1 holds 2 values for 3 joints",
    ),
    "a NaN translation": (
        edit(TRANSLATIONS_1, "1: [(0, nan, 0), (0, 0.5, 0), (0, 0.5, 0)]"),
        "/Char/Skel/Anim.translations holds a non-finite value",
    ),
    "timeCodesPerSecond 0": (
        edit("timeCodesPerSecond = 24", "timeCodesPerSecond = 0"),
        "its timeCodesPerSecond 0 is outside 1e-09 to 10000",
    ),
    "double3 translations": (
        edit("float3[] translations", "double3[] translations"),
        "/Char/Skel/Anim.translations is double3[]; UsdSkel makes it float3[]",
    ),
    "a zero rotation": (
        edit("(0.9238795, 0, 0, 0.38268343)", "(0, 0, 0, 0)"),
        "/Char/Skel/Anim holds a zero rotation quaternion",
    ),
    "a scale beyond a half float": (
        edit("1: [(1, 1, 1), (1, 1, 1), (1, 1, 1)]", "1: [(1, 1, 1), (1e6, 1, 1), (1, 1, 1)]"),
        "/Char/Skel/Anim.scales holds a non-finite value (beyond a half float)",
    ),
    "an animated joint the skeleton lacks": (
        edit(
            JOINTS + "\n            float3",
            'uniform token[] joints = ["Hips", "Hips/Spine", "Hips/Nope"]\n            float3',
        ),
        "/Char/Skel/Anim animates 'Hips/Nope', which is not a joint",
    ),
    "an animation source that is not an animation": (
        edit("rel skel:animationSource = </Char/Skel/Anim>", "rel skel:animationSource = </Char>"),
        f"{SKEL}'s skel:animationSource /Char is not a SkelAnimation",
    ),
}


@pytest.mark.parametrize("text, message", ANIMATION.values(), ids=ANIMATION.keys())
def test_a_hostile_usd_animation_is_one_located_line(text, message, tmp_path, capfd):
    animation = character_folder(tmp_path, text)
    assert_refused(run_cli("diff", animation, animation), 3, f"{animation}: {message}")
    assert capfd.readouterr().err == ""


def test_a_zero_scale_that_hides_a_part_reads(tmp_path):
    """A zero scale animates a part out of sight: legal, and read (only on a root joint,
    into which the reader folds the stage's units and transforms, is it refused)."""
    hidden = "1: [(1, 1, 1), (0, 0, 0), (1, 1, 1)]"
    animation = character_folder(tmp_path, edit("1: [(1, 1, 1), (1, 1, 1), (1, 1, 1)]", hidden))
    clip = animation_clip_usd(read_character_usd(animation))
    assert clip.scales[1, 1].tolist() == [0.0, 0.0, 0.0]
    assert clip.scales[0, 1].tolist() == [1.0, 1.0, 1.0]
    root = animation.with_name("root.usda")
    hidden_root = "1: [(0, 0, 0), (1, 1, 1), (1, 1, 1)]"
    in_centimetres = edit("metersPerUnit = 1", "metersPerUnit = 0.01")  # folded into Hips
    root.write_text(edit("1: [(1, 1, 1), (1, 1, 1), (1, 1, 1)]", hidden_root, in_centimetres))
    assert_refused(
        run_cli("diff", root, root),
        3,
        f"{root}: /Char/Skel/Anim.scales holds a zero scale on a root joint",
    )


def test_the_limits_are_checked_before_the_arrays_are_used(tmp_path):
    character = character_folder(tmp_path, BASE)
    size = character.stat().st_size
    assert_limits_refuse(
        read_character_usd,
        character,
        [
            (
                Limits(max_joints=2),
                f"{character}: {SKEL}.joints asks for 3 joints; the limit is 2, "
                "set by --max-joints",
            ),
            (
                Limits(max_file_bytes=1000),
                f"{character}: the file asks for {size} bytes; the limit is 1000, "
                "set by --max-file-size",
            ),
        ],
    )
    loaded = read_character_usd(character)
    assert_limits_refuse(
        animation_clip_usd,
        loaded,
        [
            (
                Limits(max_frames=1),
                f"{character}: /Char/Skel/Anim asks for 2 frames; the limit is 1, "
                "set by --max-frames",
            )
        ],
    )
    assert animation_clip_usd(loaded).n_frames == 2


def test_a_sublayer_is_checked_before_usd_core_reads_it(tmp_path, capfd):
    sub = "subLayers = [@./sub.usda@]\n    upAxis"
    character = character_folder(tmp_path, edit("upAxis", sub))
    (character.parent / "sub.usda").write_bytes(b'#usda 1.0\n# caf\xe9\nover "Char"\n{\n}\n')
    assert_refused(
        run_cli("inspect", character),
        3,
        f"{character}: its sublayer @./sub.usda@: line 2: byte 0xe9 is not UTF-8 "
        "(a USD text file is UTF-8)",
    )
    if hasattr(os, "mkfifo"):
        (character.parent / "sub.usda").unlink()
        os.mkfifo(character.parent / "sub.usda")  # opening it would wait for a writer
        assert_refused(
            run_cli("inspect", character),
            3,
            f"{character}: its sublayer @./sub.usda@ is not a regular file",
        )
    assert capfd.readouterr().err == ""


def test_a_fifo_given_as_the_character_is_refused(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    fifo = tmp_path / "piped.usda"
    os.mkfifo(fifo)  # usd-core opens by name: a pipe would be read as an empty layer
    assert_refused(run_cli("inspect", fifo), 3, f"{fifo}: is not a regular file")


def test_the_bad_fixtures_are_one_located_line_each(capfd):
    """What each was before: a UnicodeDecodeError, a TypeError, a usd-core exception and a
    ValueError as internal errors, a non-finite rest transform named for a NaN bind
    transform, usd-core's warnings printed, a singular matrix in scipy."""
    assert_bad_fixtures_refused(
        "usd_",
        {
            "usd_animation_of_an_unknown_type.usda": "/Model/Skel/Anim.translations is "
            "float1e308[]; UsdSkel makes it float3[]",
            "usd_invalid_xform_op.usda": "Invalid xform op: </Char.xformOorm>.",
            "usd_joint_listed_twice.usda": f"{SKEL}.joints[2] 'Hips/Spine' repeats joints[1]",
            "usd_joint_path_with_dots.usda": "Skeleton /Model/Skel.joints[2] "
            "'Shoulder/Elbow/..Hand' is not a joint path",
            "usd_nan_bind_transform.usda": f"{SKEL}.bindTransforms: joint 'Head': is not "
            "finite (NaN or infinity)",
            "usd_non_utf8_byte.usda": "line 8: byte 0xed is not UTF-8 (a USD text file is UTF-8)",
            "usd_zero_scale_rest_transform.usda": f"{SKEL}.restTransforms: joint 'Head': is "
            "singular (a zero scale or collapsed axes)",
        },
    )
    assert capfd.readouterr().err == ""


# what a USD output cannot hold (items 2, 6) ------------------------------------------------


def test_a_scale_beyond_half_floats_is_refused_and_writes_nothing(tmp_path):
    """A rest scale of 10⁶ is a valid rig (every reader takes it, BVH writes it) but a
    SkelAnimation's half-float scales cannot hold it: before, 66 NaN and 33 inf."""
    big = IDENTITY.replace(
        "(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0)", "(1e6, 0, 0, 0), (0, 1e6, 0, 0), (0, 0, 1e6, 0)"
    )
    character = character_folder(tmp_path, edit(f"{REST}{IDENTITY}", REST + big))
    out = tmp_path / "out.usda"
    out.write_bytes(b"old")
    result = run_cli("convert", strokes_file(tmp_path), "-c", character, "-o", out)
    assert_refused(
        result,
        4,
        f"{out}: cannot write USD: joint 'Hips' scales by 1e+06 in frame 0; SkelAnimation "
        "scales are half floats, 5.96e-08 to 65504",
    )
    assert out.read_bytes() == b"old"
    bvh = tmp_path / "out.bvh"
    result = run_cli("convert", strokes_file(tmp_path), "-c", character, "-o", bvh)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "char", "keys.json", "out.bvh", "out.usda", "x.usda"
    ]  # fmt: skip


MESH = """
    def Mesh "Body"
    {
        int[] faceVertexCounts = [3]
        int[] faceVertexIndices = [0, 1, 2]
        point3f[] points = [(0, 0, 0), (1, 0, 0), (0, POINT, 0)]
    }
}
"""


@pytest.mark.parametrize(
    "where, text, found",
    [
        ("points", edit("}\n}\n", "}\n" + MESH.replace("POINT", "nan")), "/Char/Body.points"),
        (
            "customData",
            edit(
                'def SkelRoot "Char"\n',
                'def SkelRoot "Char" (\n    customData = {\n'
                "        double weight = inf\n    }\n)\n",
            ),
            "/Char (customData)",
        ),
    ],  # fmt: skip
    ids=["a NaN point", "an infinite customData"],
)
def test_a_non_finite_value_of_the_source_never_reaches_a_usd_output(
    where, text, found, tmp_path, capfd
):
    """A USD character is re-emitted from its flattened stage, so whatever it holds would
    be copied through: a NaN anywhere in it is refused, naming the spec."""
    character = character_folder(tmp_path, text)
    for suffix in (".usda", ".usdc", ".usdz"):
        out = tmp_path / f"out{suffix}"
        result = run_cli("convert", strokes_file(tmp_path), "-c", character, "-o", out)
        assert_refused(
            result, 3, f"{character}: {found} holds a non-finite value (NaN or infinity)"
        )
        assert not out.exists()
    assert capfd.readouterr().err == ""


# the same bytes wherever the input sits (item 1) ------------------------------------------


def decorated_feature_stage(folder: Path) -> Path:
    """The skinning tests' feature stage (a texture, Z up, centimetres) with what a
    flattened stage turns into absolute paths of the input: a sublayer, a reference and a
    payload to a sibling layer, and asset paths in customLayerData, assetInfo and
    customData."""
    rig = write_feature_stage(folder / "feature.usda")
    (folder / "extra.usda").write_text(
        '#usda 1.0\ndef Xform "Extra"\n{\n    custom asset a = @./tex/skin.png@\n}\n'
    )
    (folder / "sub.usda").write_text(
        '#usda 1.0\nover "Char"\n{\n    custom string note = "from the sublayer"\n}\n'
    )
    layer = Sdf.Layer.FindOrOpen(str(rig))
    layer.subLayerPaths.append("./sub.usda")
    layer.customLayerData = {"source": Sdf.AssetPath("./extra.usda")}
    stage = Usd.Stage.Open(layer)
    stage.DefinePrim("/Char/Ref").GetReferences().AddReference("./extra.usda", "/Extra")
    stage.DefinePrim("/Char/Pay").GetPayloads().AddPayload("./extra.usda", "/Extra")
    root = stage.GetPrimAtPath("/Char")
    root.SetAssetInfoByKey("identifier", Sdf.AssetPath("./feature.usda"))
    root.SetCustomDataByKey("texture", Sdf.AssetPath("./tex/skin.png"))
    layer.Save()
    return rig


def test_a_usd_output_is_the_same_bytes_wherever_its_input_sits(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    decorated_feature_stage(source)
    places = [tmp_path / "a" / "deeper" / "still", tmp_path / "b"]
    strokes = key_line_file(read_character_usd(source / "feature.usda"), tmp_path / "keys.json")
    written: dict[str, list[bytes]] = {}
    for place in places:
        shutil.copytree(source, place / "character")
        character = place / "character" / "feature.usda"
        for suffix in (".usda", ".usdc", ".usdz"):
            out = place / f"out{suffix}"
            result = run_cli("convert", strokes, "-c", character, "-o", out, "-q")
            assert result.exit_code == 0, result.output
            assert result.stderr.splitlines() == [
                "sketchanim: warning: the layer's customLayerData.source: metadata asset "
                "@./extra.usda@ names a file the output does not carry; it is left out",
                "sketchanim: warning: /Char assetInfo.identifier: metadata asset "
                "@./feature.usda@ names a file the output does not carry; it is left out",
                "sketchanim: warning: /Char customData.texture: metadata asset "
                "@./tex/skin.png@ names a file the output does not carry; it is left out",
            ]
            data = out.read_bytes()
            assert str(tmp_path).encode() not in data
            written.setdefault(suffix, []).append(data)
            assert validation_errors(out) <= validation_errors(character)
        texture = place / "out_textures" / "skin.png"
        assert texture.read_bytes() == (source / "tex" / "skin.png").read_bytes()
    for suffix, (first, second) in written.items():
        assert first == second, suffix
    stage = Usd.Stage.Open(str(places[1] / "out.usda"))
    assert stage.GetPrimAtPath("/Char").GetAttribute("note").Get() == "from the sublayer"
    assert stage.GetPrimAtPath("/Char/Ref").GetAttribute("a").Get().path == (
        "./out_textures/skin.png"
    )
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Char/Skel"))
    assert len(skel.GetJointsAttr().Get()) == 5


def test_a_zero_scale_in_the_clip_writes_without_a_warning(tmp_path):
    """A part hidden by a zero scale in one frame, a scale half floats do not hold exactly
    elsewhere (so translations are re-solved under the rounded scales): the frame with the
    zero scale has no inverse to solve with and keeps its translations, the others are
    solved; no numpy warning (the suite turns warnings into errors) and a valid file."""
    from test_hostile_bvh import bent_clip, chain

    from sketchanim.engine.clip import Clip
    from sketchanim.formats.usd import write_clip_usd

    character = chain(5)
    clip = bent_clip(character, 4)
    scales = np.ones((4, 5, 3))
    scales[:, 1] = 1.1  # 1.0996 as a half float
    scales[2, 3] = 0.0
    clip = Clip(
        fps=clip.fps,
        times=clip.times,
        rotations=clip.rotations,
        translations=clip.translations,
        scales=scales,
        joint_names=clip.joint_names,
    )
    out = tmp_path / "out.usda"
    write_clip_usd(out, character, clip)
    assert validation_errors(out) == set()
    stage = Usd.Stage.Open(str(out))  # held: a prim lives only as long as its stage
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/chain/Skeleton/SketchanimAnimation"))
    assert np.array(anim.GetScalesAttr().Get(2))[3].tolist() == [0.0, 0.0, 0.0]
    held = np.array(anim.GetTranslationsAttr().Get(2))
    assert np.allclose(held, clip.translations[2], atol=1e-6)  # kept as they were
    solved = np.array(anim.GetTranslationsAttr().Get(1))
    assert not np.allclose(solved[2], clip.translations[1, 2], atol=1e-6)  # re-solved
