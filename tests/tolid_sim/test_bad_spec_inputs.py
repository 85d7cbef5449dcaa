"""Bad-input campaign for rig specs: property-based mutations of a shipped preset, in-process and through
``tolid-sim check-spec`` / ``tolid-sim presets``.

Every mutation either still validates (and round-trips) or fails with one :class:`SpecError` line
``<file>: <field.path>: <what and fix>`` whose field path is the mutated field or one of its parents;
through the CLI the same line comes out as ``error: ...`` with exit status 2 and no traceback.
Mutations invalid by construction (non-finite or absurd numbers, wrong types, unknown keys, missing
required keys) must fail.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tolid_sim import presets
from tolid_sim.cli import main
from tolid_sim.cli_testing import expect_clean_error, run_cli
from tolid_sim.errors import SpecError
from tolid_sim.spec import RigSpec, load_rig_dict
from tolid_sim.spec_cli import summary

ROOT = Path(__file__).resolve().parents[2]
BASE: dict[str, Any] = yaml.safe_load((ROOT / "sensors" / "nuscenes.yaml").read_text())
# a second preset with other shapes (FOV intrinsics, resolution_deg azimuth, uniform beams)
OUSTER: dict[str, Any] = yaml.safe_load((ROOT / "sensors" / "ouster128.yaml").read_text())

Path_ = tuple[str | int, ...]


def _walk(node: Any, path: Path_ = ()) -> Iterator[tuple[Path_, Any]]:
    """Every (path, value) below ``node``, parents before children (the root excluded)."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        yield (*path, key), value
        yield from _walk(value, (*path, key))


def _show(path: Path_) -> str:
    """The field path as messages print it: ``lidars[0].mount.translation[1]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + part
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _paths(doc: dict[str, Any]) -> tuple[list[Path_], list[Path_], list[Path_], list[Path_]]:
    """(numeric leaves, all scalar leaves, mappings (root included), every node) of ``doc``."""
    nodes = list(_walk(doc))
    numeric = [p for p, v in nodes if _is_number(v)]
    scalars = [p for p, v in nodes if not isinstance(v, dict | list)]
    mappings: list[Path_] = [(), *(p for p, v in nodes if isinstance(v, dict))]
    return numeric, scalars, mappings, [p for p, _ in nodes]


DOCS = {"nuscenes": BASE, "ouster128": OUSTER}
PATHS = {name: _paths(doc) for name, doc in DOCS.items()}
# keys whose absence makes any spec invalid (no default, or "exactly one of" partners)
REQUIRED = {"name", "lidars", "mount", "beams", "azimuth", "translation", "elevation_deg", "size"}
REQUIRED |= {"intrinsics", "fx", "fy", "cx", "cy", "hfov_deg", "columns", "resolution_deg", "min", "max"}
REQUIRED |= {"count"}


def _required(path: Path_) -> bool:
    """Whether deleting the node at ``path`` must make the spec invalid."""
    key = path[-1]
    if not isinstance(key, str) or key not in REQUIRED:
        return False
    return not (key in ("min", "max") and path[-2] == "range_m")  # RangeLimits has defaults


ALWAYS_BAD_NUMBERS = [math.nan, math.inf, -math.inf, 1e12, -1e12, 1e300, -1e300, 10**400, -(10**400)]
WRONG_TYPES: list[Any] = [{"nested": [1, 2]}, [[1.0, 2.0]], {"": None}]
ANY_VALUE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e-300, 2**63, 10**400, "1.5", "abc", "", "nan", "-inf"]),
    st.text(max_size=12),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _get(doc: Any, path: Path_) -> Any:
    for part in path:
        doc = doc[part]
    return doc


def _set(doc: dict[str, Any], path: Path_, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _delete(doc: dict[str, Any], path: Path_) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    del _get(doc, path[:-1])[path[-1]]
    return doc


def _outcome(doc: Any, source: str = "bad.yaml") -> RigSpec | str:
    """The validated spec, or the one-line :class:`SpecError` message (any other exception propagates)."""
    try:
        return load_rig_dict(doc, source)
    except SpecError as err:
        return str(err)


def _shown_field(msg: str, source: str = "bad.yaml") -> str:
    assert msg.startswith(f"{source}: ") and "\n" not in msg, msg
    return msg.removeprefix(f"{source}: ").split(": ", 1)[0]


def _within(inner: str, outer: str) -> bool:
    """``inner`` is the field path ``outer`` or lies below it."""
    return inner == outer or inner.startswith((outer + ".", outer + "["))


def _assert_names(msg: str, path: Path_, allow_top: bool = False, deleted: bool = False) -> None:
    """``msg`` names the mutated field, one of its parents, or a field inside the new value.

    After a deletion the mapping or list that lost the entry is what is incomplete (a deleted list entry
    shifts its successors; a deleted ``hfov_deg`` makes the intrinsics pinhole ones, missing ``fx``), so
    it, its parents and anything inside it count as the field.
    """
    shown = _shown_field(msg)
    if allow_top and shown == "(top level)" and "unique" in msg:
        return  # a renamed sensor now clashes with another: the clash is across the rig
    assert shown != "(top level)", (path, msg)
    field = _show(path[:-1] if deleted else path)
    assert not field or _within(field, shown) or _within(shown, field), (path, msg)


def _assert_valid_or_named(doc: dict[str, Any], path: Path_) -> None:
    out = _outcome(doc)
    if isinstance(out, RigSpec):
        assert load_rig_dict(out.to_dict()) == out  # a valid mutation round-trips
        assert len(out.digest()) == 64
        assert "rays per sweep" in summary(out)  # and check-spec can summarise it
    else:
        _assert_names(out, path, allow_top=True)


# --- in-process properties ---------------------------------------------------------------------------


@given(doc=st.sampled_from(sorted(DOCS)), data=st.data(), value=st.sampled_from(ALWAYS_BAD_NUMBERS))
def test_absurd_number_rejected_naming_field(doc, data, value):
    path = data.draw(st.sampled_from(PATHS[doc][0]), label="path")
    out = _outcome(_set(DOCS[doc], path, value))
    assert isinstance(out, str), f"{_show(path)} = {value!r} silently accepted"
    _assert_names(out, path)


@given(doc=st.sampled_from(sorted(DOCS)), data=st.data(), value=st.sampled_from(WRONG_TYPES))
def test_wrong_type_rejected_naming_field(doc, data, value):
    path = data.draw(st.sampled_from(PATHS[doc][1]), label="path")
    out = _outcome(_set(DOCS[doc], path, value))
    assert isinstance(out, str), f"{_show(path)} = {value!r} silently accepted"
    _assert_names(out, path)


@given(doc=st.sampled_from(sorted(DOCS)), data=st.data())
def test_unknown_key_rejected_naming_it(doc, data):
    where = data.draw(st.sampled_from(PATHS[doc][2]), label="mapping")
    out = _outcome(_set(DOCS[doc], (*where, "zz_bogus"), 1.0))
    assert isinstance(out, str) and "unknown key" in out, out
    assert _shown_field(out) == _show((*where, "zz_bogus")), out


@given(doc=st.sampled_from(sorted(DOCS)), data=st.data())
def test_deleted_node_valid_or_named(doc, data):
    path = data.draw(st.sampled_from(PATHS[doc][3]), label="path")
    out = _outcome(_delete(DOCS[doc], path))
    if _required(path):
        assert isinstance(out, str), f"{_show(path)} deleted, silently accepted"
    if isinstance(out, str):
        _assert_names(out, path, allow_top=True, deleted=True)


@given(doc=st.sampled_from(sorted(DOCS)), data=st.data(), value=ANY_VALUE)
def test_any_value_anywhere_valid_or_named(doc, data, value):
    path = data.draw(st.sampled_from(PATHS[doc][3]), label="path")
    _assert_valid_or_named(_set(DOCS[doc], path, value), path)


@given(
    data=st.data(),
    value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**20), 10**20)),
)
def test_numbers_valid_or_named(data, value):
    path = data.draw(st.sampled_from(PATHS["nuscenes"][0]), label="path")
    doc = _set(BASE, path, value)
    _assert_valid_or_named(doc, path)
    if not (isinstance(value, float) and math.isfinite(value)) and not isinstance(value, int):
        assert isinstance(_outcome(doc), str), f"{_show(path)} = {value!r} silently accepted"


# --- the real CLI -----------------------------------------------------------------------------------------

_COUNTER = itertools.count()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("bad_specs")


def _check_spec_fails(workdir: Path, doc: Any, needle: str | None = None) -> str:
    """Write ``doc`` as YAML, run ``check-spec`` on it and expect the in-process message as its error."""
    path = workdir / f"case{next(_COUNTER)}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    expected = _outcome(yaml.safe_load(path.read_text()), str(path))
    assert isinstance(expected, str), "the mutation must be invalid"
    return expect_clean_error(
        main, ["check-spec", str(path)], f"error: {expected}", *([needle] if needle else [])
    )


_CLI_SETTINGS = settings(suppress_health_check=[HealthCheck.function_scoped_fixture])


@_CLI_SETTINGS
@given(data=st.data(), value=st.sampled_from(ALWAYS_BAD_NUMBERS))
def test_cli_absurd_numbers(workdir, data, value):
    path = data.draw(st.sampled_from(PATHS["nuscenes"][0]), label="path")
    line = _check_spec_fails(workdir, _set(BASE, path, value))
    assert "Traceback" not in line


@_CLI_SETTINGS
@given(data=st.data(), value=st.sampled_from(WRONG_TYPES))
def test_cli_wrong_types(workdir, data, value):
    path = data.draw(st.sampled_from(PATHS["ouster128"][1]), label="path")
    _check_spec_fails(workdir, _set(OUSTER, path, value))


@_CLI_SETTINGS
@given(doc=st.sampled_from(sorted(DOCS)), data=st.data())
def test_cli_unknown_keys(workdir, doc, data):
    where = data.draw(st.sampled_from(PATHS[doc][2]), label="mapping")
    _check_spec_fails(workdir, _set(DOCS[doc], (*where, "zz_bogus"), [1]), "unknown key")


@_CLI_SETTINGS
@given(doc=st.sampled_from(sorted(DOCS)), data=st.data())
def test_cli_missing_required(workdir, doc, data):
    required = [p for p in PATHS[doc][3] if _required(p)]
    path = data.draw(st.sampled_from(required), label="path")
    _check_spec_fails(workdir, _delete(DOCS[doc], path))


# Return modes, echoes and divergence (issue 15, Bad input): each case one line naming its field, in process
# and through check-spec.
_L = ("lidars", 0)
ECHO_CASES: list[tuple[Path_, Any, str]] = [
    ((*_L, "returns"), "first", "'strongest', 'last' or 'dual'"),
    ((*_L, "returns"), "Dual", "'strongest', 'last' or 'dual'"),
    ((*_L, "returns"), 2, "'strongest', 'last' or 'dual'"),
    ((*_L, "no_return_points"), "zero", "'omit' or 'origin'"),
    ((*_L, "echo_separation_m"), 0, "greater than 0"),
    ((*_L, "echo_separation_m"), -1.0, "greater than 0"),
    ((*_L, "echo_separation_m"), 1e9, "MAX_ECHO_SEPARATION_M"),
    ((*_L, "echo_separation_m"), math.nan, "finite"),
    ((*_L, "echo_separation_m"), math.inf, "finite"),
    ((*_L, "divergence", "horizontal_mrad"), -1.0, "greater than or equal to 0"),
    ((*_L, "divergence", "vertical_mrad"), -0.5, "greater than or equal to 0"),
    ((*_L, "divergence", "subrays"), 0, "greater than or equal to 1"),
    ((*_L, "divergence", "subrays"), -3, "greater than or equal to 1"),
    ((*_L, "divergence", "subrays"), 17, "MAX_SUBRAYS"),
]


@pytest.mark.parametrize(("path", "value", "words"), ECHO_CASES, ids=lambda x: str(x))
def test_echo_and_divergence_fields_rejected_naming_the_field(workdir, path, value, words):
    doc = _set(BASE, path, value)
    msg = _outcome(doc)
    assert isinstance(msg, str), f"{_show(path)} = {value!r} silently accepted"
    assert _shown_field(msg) == _show(path), msg  # the field itself, not a parent
    assert words in msg, msg
    line = _check_spec_fails(workdir, doc, words)
    assert _show(path) in line


# A rig's conditions block (issue 16, Bad input): unknown names, severities outside 1-3, a condition given
# twice, wrong shapes and a condition the rig cannot have: one line naming conditions.
CONDITION_CASES: list[tuple[Any, str]] = [
    (["haze:1"], "unknown condition 'haze'"),
    (["fog:4"], "severity 4 of fog"),
    (["fog:0"], "severity 0 of fog"),
    (["fog"], "expected NAME:SEVERITY"),
    (["fog:two"], "not a whole number"),
    ([{"name": "fog"}], "missing required field"),
    ([{"name": "fog", "severity": True}], "valid integer"),
    ([{"name": "fog", "severity": 2, "level": "heavy"}], "unknown key"),
    ([3], "expected a condition as NAME:SEVERITY"),
    ("fog:2", "valid list"),
    (["fog:1", "fog:2"], "fog:1 and fog:2 both given"),
]


@pytest.mark.parametrize(("value", "words"), CONDITION_CASES, ids=lambda x: str(x))
def test_conditions_block_rejected_naming_it(workdir, value, words):
    doc = _set(BASE, ("conditions",), value)
    msg = _outcome(doc)
    assert isinstance(msg, str), f"conditions = {value!r} silently accepted"
    assert "conditions" in msg and words in msg, msg
    _check_spec_fails(workdir, doc, words)


def test_conditions_block_a_rig_cannot_have(workdir):
    """cross_sensor:3 keeps a quarter of the channels: a 12-channel LiDAR would keep 3 of them."""
    doc = _set(BASE, ("conditions",), ["cross_sensor:3"])
    beams = doc["lidars"][0]["beams"]
    beams["elevation_deg"] = beams["elevation_deg"][:12]
    for key in ("azimuth_offset_deg", "time_offset_us", "origin_offset_m"):
        beams.pop(key, None)
    msg = _outcome(doc)
    assert isinstance(msg, str) and "cross_sensor:3" in msg and "12 channels" in msg, msg
    _check_spec_fails(workdir, doc, "already too small")
    assert isinstance(_outcome(_set(doc, ("conditions",), ["cross_sensor:2"])), RigSpec)  # keeps 6


def test_conditions_block_valid_forms():
    for value in (["fog:2"], [{"name": "fog", "severity": 2}], ["fog:1", "snow:3"], []):
        out = _outcome(_set(BASE, ("conditions",), value))
        assert isinstance(out, RigSpec), out
        assert [f"{c.name}:{c.severity}" for c in out.conditions] == [
            v if isinstance(v, str) else f"{v['name']}:{v['severity']}" for v in value
        ]


def test_echo_and_divergence_fields_in_bounds_still_valid():
    """The bounds themselves are accepted: the cases above fail for their value only."""
    for path, value in [
        ((*_L, "returns"), "dual"),
        ((*_L, "returns"), "last"),
        ((*_L, "no_return_points"), "omit"),
        ((*_L, "echo_separation_m"), 0.3),
        ((*_L, "divergence", "horizontal_mrad"), 0.0),
        ((*_L, "divergence", "subrays"), 16),
    ]:
        out = _outcome(_set(BASE, path, value))
        assert isinstance(out, RigSpec), out


FILE_CASES: dict[str, tuple[str | bytes, str]] = {  # name -> (content, words in the error line)
    "empty.yaml": ("", "the file is empty"),
    "blank.yaml": ("\n\n# only a comment\n", "the file is empty"),
    "list.yaml": ("- 1\n- 2\n", "got list"),
    "scalar.yaml": ("42\n", "got int"),
    "string.yaml": ("just some words\n", "got str"),
    "syntax.yaml": ("name: x\nlidars: [\n", "YAML syntax error"),
    "tabs.yaml": ("name: x\n\tlidars: 1\n", "YAML syntax error"),
    "binary.yaml": (b"\xff\xfe\x00\x9c garbage", "not a text file"),
    "nul.yaml": ("\x00\x01\x02", "YAML syntax error"),
    "deep.yaml": ("[" * 5000 + "]" * 5000, "nested too deeply"),
    "unhashable.yaml": ("{[1]: 2}\n", "YAML syntax error"),
    "int_keys.yaml": ("name: x\nlidars:\n  - {1: 2}\n", "lidars[0]"),
    "lidars_mapping.yaml": ("name: x\nlidars: {a: 1}\n", "lidars: Input should be a valid list"),
    "lidars_scalar.yaml": ("name: x\nlidars: 7\n", "lidars"),
    "lidar_list_of_lists.yaml": ("name: x\nlidars: [[1, 2]]\n", "lidars[0]"),
    "both_lidar_keys.yaml": ("name: x\nlidar: {}\nlidars: []\n", "not both"),
    "name_mapping.yaml": ("name: {a: b}\nlidars: []\n", "name"),
    "name_null.yaml": ("name:\nlidars:\n", "name"),
    "bad_name.yaml": ("name: 'a b/c'\nlidars: []\n", "name"),
    "deep_nonsense.yaml": ("name: x\nlidars: [{mount: {translation: {a: {b: {c: [1]}}}}}]\n", "lidars[0]"),
    "anchors.yaml": ("name: x\nlidars: &l [[1, 2], [3]]\ncameras: *l\n", "lidars[0]"),
}


@pytest.mark.parametrize("name", sorted(FILE_CASES))
def test_cli_bad_files(tmp_path, name):
    content, words = FILE_CASES[name]
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    expect_clean_error(main, ["check-spec", str(path)], str(path), words)


def test_cli_bad_paths_and_args(tmp_path):
    known = ", ".join(presets.preset_names("sensors"))
    expect_clean_error(main, ["check-spec", "no_such_rig"], "unknown rig preset 'no_such_rig'", known)
    expect_clean_error(main, ["check-spec", "NUSCENES"], "unknown rig preset", known)
    expect_clean_error(main, ["check-spec", str(tmp_path / "missing.yaml")], "file not found")
    expect_clean_error(main, ["check-spec", str(tmp_path / "missing")], "file not found")
    expect_clean_error(main, ["check-spec", str(tmp_path)], "is a folder")
    (tmp_path / "dir.yaml").mkdir()
    expect_clean_error(main, ["check-spec", str(tmp_path / "dir.yaml")], "is a folder")
    expect_clean_error(main, ["check-spec"], "required")
    expect_clean_error(main, ["check-spec", "nuscenes", "waymo"], "unrecognized arguments")


def test_cli_good_spec_still_passes(tmp_path):
    """The campaign's base documents are valid: each mutation above is the only thing wrong."""
    for name, doc in DOCS.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(doc))
        out = run_cli(main, ["check-spec", str(path)])
        assert out.status == 0 and "rays per sweep" in out.stdout, out.stderr


# --- tolid-sim presets on broken preset folders -----------------------------------------------------------

BROKEN_PRESETS: dict[str, tuple[str | bytes, str]] = {
    "listed.yaml": ("- a\n- b\n", "got list"),
    "empty.yaml": ("", "the file is empty"),
    "nan_rate.yaml": (yaml.safe_dump(_set(BASE, ("lidars", 0, "rate_hz"), math.nan)), "lidars[0].rate_hz"),
    "huge.yaml": (
        yaml.safe_dump(_set(BASE, ("lidars", 0, "azimuth", "columns"), 10**12)),
        "MAX_COLUMNS",
    ),
    "binary.yaml": (b"\x89PNG\r\n\x1a\n\xff\xfe", "not a text file"),
}


@pytest.mark.parametrize("name", sorted(BROKEN_PRESETS))
def test_presets_with_a_broken_preset(tmp_path, monkeypatch, name):
    for kind in presets.KINDS:
        (tmp_path / kind).mkdir()
    (tmp_path / "sensors" / "aaa.yaml").write_text(yaml.safe_dump(BASE))
    content, words = BROKEN_PRESETS[name]
    target = tmp_path / "sensors" / name
    target.write_bytes(content) if isinstance(content, bytes) else target.write_text(content)
    monkeypatch.setattr(presets, "preset_dir", lambda kind: tmp_path / kind)
    expect_clean_error(main, ["presets"], str(target), words)


def test_presets_bad_args_and_directory_preset(tmp_path, monkeypatch):
    expect_clean_error(main, ["presets", "nuscenes"], "unrecognized arguments")
    expect_clean_error(main, ["presets", "--kind", "x"], "unrecognized arguments")
    for kind in presets.KINDS:
        (tmp_path / kind).mkdir()
    (tmp_path / "sensors" / "folder.yaml").mkdir()
    monkeypatch.setattr(presets, "preset_dir", lambda kind: tmp_path / kind)
    expect_clean_error(main, ["presets"], "folder.yaml", "is a folder")
