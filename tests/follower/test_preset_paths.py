"""A preset's relative calibration_file is read beside the preset when it is there (the preset and its bench
calibration travel together: an installed package, any working directory); otherwise the path is kept as given."""

from pathlib import Path

from services.follower.config import load_preset


def _preset(folder: Path, calibration: str) -> Path:
    p = folder / "bench.toml"
    p.write_text(f'name = "bench"\ncalibration_file = "{calibration}"\n')
    return p


def test_a_calibration_beside_the_preset_is_found_from_any_directory(tmp_path, monkeypatch):
    (tmp_path / "presets").mkdir()
    (tmp_path / "presets" / "cal.json").write_text("{}")
    preset = _preset(tmp_path / "presets", "cal.json")
    monkeypatch.chdir(tmp_path)  # not the preset's folder
    cfg = load_preset(str(preset))
    assert Path(cfg.calibration_file) == tmp_path / "presets" / "cal.json"


def test_a_path_not_beside_the_preset_is_kept_as_given(tmp_path):
    (tmp_path / "presets").mkdir()
    preset = _preset(tmp_path / "presets", "elsewhere/cal.json")
    assert load_preset(str(preset)).calibration_file == "elsewhere/cal.json"


def test_an_absolute_path_is_kept(tmp_path):
    cal = tmp_path / "abs.json"
    cal.write_text("{}")
    (tmp_path / "presets").mkdir()
    preset = _preset(tmp_path / "presets", str(cal))
    assert load_preset(str(preset)).calibration_file == str(cal)
