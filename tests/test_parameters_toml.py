"""``to_toml`` writes a ``params.toml`` that TOML and :func:`load_parameter_set` read back unchanged.

Guards the promise that ``--params params.toml`` reproduces a run: a multi-line ``[meta]
description`` once gave a file the loader rejected ("Illegal character '\\n'"), because strings
were escaped by hand. The property test writes a user file (with tomli-w) holding the strings,
floats, booleans and nested tables a user may write, loads it, writes it with ``to_toml`` and reads
that back twice: as plain TOML (``tomllib``: exact values) and as a parameter set.
"""

import tempfile
import tomllib
from pathlib import Path

import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from xh_dae.parameters import load_parameter_set, to_toml

TRICKY = ["", "line one\nline two", "crlf\r\nend", 'say "hi"', "back\\slash", '"""', "'''", "tab\there",
          "nul \x00 del \x7f", "ünïcødé ✓ 日本語 🚀", "line\u2028separator", "# not a comment", "[meta]"]
texts = st.one_of(st.text(), st.sampled_from(TRICKY))
finite = st.floats(allow_nan=False, allow_infinity=False)  # subnormals, -0.0, 1.8e308 included
positive = st.floats(min_value=5e-324, max_value=1e300)
nonnegative = st.floats(min_value=0.0, max_value=1.7e308)
scalars = st.one_of(texts, finite, st.booleans())
tables = st.recursive(st.dictionaries(texts, scalars, max_size=3),
                      lambda inner: st.dictionaries(texts, st.one_of(scalars, inner), max_size=3), max_leaves=8)


@st.composite
def user_files(draw) -> dict:
    """A partial user parameter file on the default set, as a TOML document (dict)."""
    values = {
        "subsidence": draw(st.floats(min_value=-0.1, max_value=0.1)),  # |d| < l - r = 0.48 m
        "rod_youngs_modulus": draw(positive),
        "contact_stiffness": draw(positive),
        "gravity": draw(nonnegative),
        "double_acting": draw(st.booleans()),
        "rod_length_model": draw(st.sampled_from(["tdc", "paper"])),
    }
    lo, hi = sorted(draw(st.lists(finite, min_size=2, max_size=2, unique=True)))
    meta = {"name": draw(texts), "description": draw(texts), "notes": draw(tables)}
    return {"base": "default", **values, "bounds": {"subsidence": [lo, hi]}, "meta": meta}


@settings(max_examples=60, deadline=None)
@given(doc=user_files())
def test_to_toml_round_trips_through_tomllib_and_the_loader(doc):
    with tempfile.TemporaryDirectory() as tmp:
        user = Path(tmp) / "user.toml"
        user.write_text(tomli_w.dumps(doc), encoding="utf-8")
        ps = load_parameter_set(user)
        text = to_toml(ps)
        written = tomllib.loads(text)
        bounds = written.pop("bounds")
        meta = written.pop("meta")
        assert written == {k: v for k, v in ps.items() if v is not None}
        assert bounds == {k: list(b) for k, b in ps.bounds.items()}
        assert bounds["subsidence"] == doc["bounds"]["subsidence"]
        assert meta == ps.meta  # the user's [meta] over the base set's (its sources list)
        assert {k: meta[k] for k in doc["meta"]} == doc["meta"]  # nested tables included
        again_path = Path(tmp) / "params.toml"
        again_path.write_text(text, encoding="utf-8")
        again = load_parameter_set(again_path)
        assert again.to_dict() == ps.to_dict()
        assert again.bounds == ps.bounds
        assert again.name == ps.name == doc["meta"]["name"]
        assert to_toml(again) == text


def test_multi_line_description_gives_a_params_toml_the_loader_accepts(tmp_path):
    user = tmp_path / "mine.toml"
    user.write_text('base = "default"\nsubsidence = 2e-4\n[meta]\n'
                    'description = """Bench rig, 2nd shoe.\nMeasured "d" by feeler gauge."""\n')
    ps = load_parameter_set(user)
    out = tmp_path / "params.toml"
    out.write_text(to_toml(ps))
    again = load_parameter_set(out)
    assert again.meta["description"] == 'Bench rig, 2nd shoe.\nMeasured "d" by feeler gauge.'
    assert again.to_dict() == ps.to_dict()


def test_default_set_layout_and_values(tmp_path, default_params):
    text = to_toml(default_params)
    lines = text.splitlines()
    assert lines[0] == "# resolved parameter set 'default' written by xh-dae (SI units)"
    assert "subsidence = 0.0001  # [m]" in lines and "double_acting = false" in lines
    assert "subsidence = [0.0, 0.001]" in lines  # bounds stay on one line
    f = tmp_path / "params.toml"
    f.write_text(text)
    again = load_parameter_set(f)
    assert again.to_dict() == default_params.to_dict() and again.bounds == default_params.bounds
