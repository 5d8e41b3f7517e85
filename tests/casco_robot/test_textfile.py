"""One reader for user text files: a file that is not UTF-8 is named with the byte and its offset, never a
UnicodeDecodeError traceback (issue 31)."""

from __future__ import annotations

import codecs
import json

import pytest

from casco_app.cli import main
from casco_robot.errors import CascoError, ConfigError, SceneFormatError
from casco_robot.scenarios import tabletop_instance
from casco_robot.scene_file import load_scene, save_scene
from casco_robot.textfile import NotText, decode_text, read_text

LATIN1 = 'format = "casco-label-table"\n# caf\xe9\n'.encode("latin-1")


def test_decode_text_names_the_byte_and_its_offset():
    with pytest.raises(NotText) as e:
        decode_text(LATIN1)
    assert e.value.offset == LATIN1.index(b"\xe9") and "byte 0xe9 at offset" in e.value.problem
    with pytest.raises(NotText, match="offset 107"):
        decode_text(b"\xff", base_offset=107)
    assert decode_text(codecs.BOM_UTF8 + "é".encode()) == "é"
    assert decode_text("é".encode("utf-16")) == "é"


@pytest.mark.parametrize(
    "content",
    [
        None,
        "folder",
        'a = "é"\n'.encode("utf-8-sig"),
        'a = "é"\n'.encode("utf-16"),
        LATIN1,
        codecs.BOM_UTF16_LE + b"\x00\xd8",
    ],
)
def test_read_text_says_what_the_config_reader_says(tmp_path, content):
    """casco_app.config.read_text moves here: the same text, the same messages."""
    from casco_app import config

    p = tmp_path / "c.toml"
    if content == "folder":
        p.mkdir()
    elif content is not None:
        p.write_bytes(content)
    results = []
    for reader in (config.read_text, read_text):
        try:
            results.append(("text", reader(p, "configuration file")))
        except ConfigError as e:
            results.append(("error", str(e)))
    assert results[0] == results[1]


def test_a_latin1_label_table_is_one_line_naming_the_file_and_offset(tmp_path, capsys):
    scene = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
    labels = tmp_path / "labels.toml"
    labels.write_bytes(LATIN1)
    assert main(["risk", str(scene), "--labels", str(labels)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(labels) in err[0] and "byte 0xe9 at offset" in err[0], err


def test_a_latin1_intrinsics_file_is_an_error_naming_it(tmp_path):
    from calibration.cli import _read_json

    f = tmp_path / "intrinsics.json"
    f.write_bytes('{"model": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(CascoError, match="intrinsics.json: not UTF-8 text \\(byte 0xe9 at offset 14\\)"):
        _read_json(f)


def test_a_latin1_task_file_is_one_line(tmp_path, capsys):
    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--objects", "2", "--out", str(rec)]) == 0
    (rec / "casco-task.json").write_bytes('{"target_label": "caf\xe9"}'.encode("latin-1"))
    capsys.readouterr()
    assert main(["run", "--recording", str(rec), "--plan-only", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "casco-task.json" in err[0] and "offset" in err[0], err


def test_binary_scene_and_recording_manifests_name_the_offset(tmp_path):
    d = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
    raw = (d / "scene.json").read_bytes()
    (d / "scene.json").write_bytes(raw[:40] + b"\xc3\x28" + raw[40:])
    with pytest.raises(SceneFormatError, match="byte 0xc3 at offset 40"):
        load_scene(d)
    from perception.sources import RecordingFormatError, RecordingSource

    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--objects", "2", "--out", str(rec)]) == 0
    doc = json.loads((rec / "recording.json").read_text())
    (rec / "recording.json").write_bytes(json.dumps(doc).encode() + b"\n\x00\xfe\xff")
    with pytest.raises(RecordingFormatError, match="offset"):
        RecordingSource(rec)
