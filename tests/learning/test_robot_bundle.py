"""A model as bytes (server/learning/robots/bundle.py): the same hash from a folder or any
zip of it, only the files the MJCF names, and a clear refusal for every bad zip."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from server.learning.errors import InvalidInputError
from server.learning.robots import bundle as bundle_module
from server.learning.robots.bundle import ModelBundle
from tests.robot_models import HAND_OBJ, TINY_ARM, tiny_arm_zip, write_tiny_arm, zip_of


def test_folder_and_zip_give_one_hash_and_a_model_without_the_files(tmp_path: Path) -> None:
    path = write_tiny_arm(tmp_path / "arm")
    (tmp_path / "arm" / "notes.txt").write_text("not part of the model")
    from_folder = ModelBundle.from_file(path)
    assert set(from_folder.files) == {"tiny_arm.xml", "meshes/hand.obj"}  # notes.txt left out
    # A zip with a top folder, other files and another compression: the same model.
    with_junk = zip_of(
        {
            "upload/tiny_arm.xml": TINY_ARM,
            "upload/meshes/hand.obj": HAND_OBJ,
            "upload/README": "x",
            "other/unrelated.stl": b"\0" * 10,
        }
    )
    from_zip = ModelBundle.from_zip(with_junk, root="upload/tiny_arm.xml")
    assert from_zip.sha256 == from_folder.sha256
    assert ModelBundle.from_zip(tiny_arm_zip()).sha256 == from_folder.sha256  # default root
    assert from_folder.to_zip() == from_zip.to_zip()  # deterministic bytes
    for file in (tmp_path / "arm").rglob("*"):
        if file.is_file():
            file.unlink()
    model = from_zip.spec().compile()  # nothing on disk: the bytes are enough
    assert (model.njnt, model.nmesh) == (4, 1)


def test_any_changed_byte_changes_the_hash() -> None:
    base = ModelBundle.from_zip(tiny_arm_zip())
    moved = ModelBundle.from_zip(
        zip_of({"tiny_arm.xml": TINY_ARM, "meshes/hand.obj": HAND_OBJ.replace("0.04", "0.05")})
    )
    assert moved.sha256 != base.sha256 and len(base.sha256) == 64


def test_includes_are_followed_and_inlined(tmp_path: Path) -> None:
    body = TINY_ARM.split("<worldbody>")[1].split("</worldbody>")[0]
    arm = f"<mujoco><worldbody>{body}</worldbody></mujoco>"
    scene = TINY_ARM.split("<worldbody>")[0] + '<include file="parts/arm.xml"/>'
    scene += TINY_ARM.split("</worldbody>")[1]
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "arm.xml").write_text(arm)
    (tmp_path / "scene.xml").write_text(scene)
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "hand.obj").write_text(HAND_OBJ)
    bundle = ModelBundle.from_file(tmp_path / "scene.xml")
    assert set(bundle.files) == {"scene.xml", "parts/arm.xml", "meshes/hand.obj"}
    assert bundle.spec().compile().njnt == 4


@pytest.mark.parametrize(
    ("files", "root", "message"),
    [
        (
            {"tiny_arm.xml": TINY_ARM},
            None,
            "mesh 'hand': 'meshes/hand.obj' is missing from the zip",
        ),
        (
            {
                "tiny_arm.xml": TINY_ARM.replace('file="hand.obj"', 'file="../../etc/passwd"'),
                "meshes/hand.obj": HAND_OBJ,
            },
            None,
            "outside the model's folder (path traversal)",
        ),
        ({"../evil.xml": TINY_ARM}, None, "outside the model's folder (path traversal)"),
        ({"/abs/arm.xml": TINY_ARM}, None, "absolute paths are not allowed"),
        ({"a.xml": TINY_ARM, "b.xml": TINY_ARM}, None, "several MJCF files"),
        ({"meshes/hand.obj": HAND_OBJ}, None, "holds no .xml"),
        ({"tiny_arm.xml": "<mujoco><worldbody>"}, None, "not valid XML"),
        ({"tiny_arm.xml": TINY_ARM}, "other.xml", "'other.xml' is not in the zip"),
    ],
)
def test_bad_zips_are_refused_with_the_reason(
    files: dict[str, str], root: str | None, message: str
) -> None:
    with pytest.raises(InvalidInputError) as info:
        ModelBundle.from_zip(zip_of(files), root=root)
    assert message in str(info.value)


def test_not_a_zip_and_an_oversized_one_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(InvalidInputError, match="not a zip file"):
        ModelBundle.from_zip(b"PK\x03\x04 this is no zip")
    monkeypatch.setattr(bundle_module, "MAX_UNPACKED_BYTES", 1000)  # a bomb's measure
    with pytest.raises(InvalidInputError, match="unpacked, the zip is over 1000 bytes"):
        ModelBundle.from_zip(tiny_arm_zip())


def test_a_symbolic_link_in_the_zip_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "link.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("tiny_arm.xml", TINY_ARM)
        link = zipfile.ZipInfo("meshes/hand.obj")
        link.external_attr = 0o120777 << 16  # S_IFLNK
        archive.writestr(link, "/etc/passwd")
    with pytest.raises(InvalidInputError, match="symbolic link"):
        ModelBundle.from_zip(path.read_bytes())
