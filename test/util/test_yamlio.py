"""util/yamlio: configuration files read as users write them; errors name the file and the key."""
import pytest

from hsv_rom_sim.util.yamlio import load_yaml, read_config


def test_exponent_numbers_without_a_decimal_point_are_floats():
    doc = load_yaml("a: 3e-4\nb: 1.0e-3\nc: 12\nd: 1e3\ne: -2E+2\nf: abc\ng: 3e\nh: '1e-3'\ni: .5\n")
    assert doc == {"a": 3e-4, "b": 1e-3, "c": 12, "d": 1000.0, "e": -200.0, "f": "abc", "g": "3e",
                   "h": "1e-3", "i": 0.5}
    assert isinstance(doc["c"], int) and isinstance(doc["d"], float)


def test_read_config_reads_them_and_names_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("compression_tol: 3e-4\n")
    cfg, base = read_config(p, ["compression_tol"])
    assert cfg == {"compression_tol": 3e-4} and base == tmp_path
    with pytest.raises(ValueError, match="unknown keys \\['tol'\\]"):
        read_config({"tol": 1}, ["compression_tol"])


def test_nothing_in_a_file_is_executed(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("a: !!python/object/apply:os.system ['echo hacked']\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        read_config(p, ["a"])
