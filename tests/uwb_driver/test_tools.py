"""`uwbf uwb calibrate-offset` against the emulator on a real pty, and `uwbf uwb characterize` on the dataset."""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import numpy as np
import pytest

from conftest import DATASETS, uwbf_cmd
from schemas.uwb import UwbMeasurement
from services.uwb_driver.calibration import Calibration
from sim.devices.qorvo import QorvoEmulator

ROOT = DATASETS / "uwb-characterization"


def feeder(emu: QorvoEmulator, stop: threading.Event, sigma_deg: float = 2.0) -> threading.Thread:
    """The tag at 0 deg: PDoA noise around 0 (the emulator adds its board offset), fast to keep the test short."""

    def run():
        rng = np.random.default_rng(7)
        block = 0
        while not stop.is_set():
            if emu.running:
                emu.feed(UwbMeasurement(stamp=0, block=block, range_m=1.5, aoa_rad=0.0, pdoa_rad=math.radians(rng.normal(0, sigma_deg)), fom=100))
                block += 1
            time.sleep(0.003)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("generation", ["1.0", "1.1"])
def test_calibrate_offset_measures_writes_and_saves(generation, tmp_path, procs):
    link = str(tmp_path / "ttyUWB")
    stop = threading.Event()
    with QorvoEmulator(link, generation) as emu:
        emu.pdoa_hw_offset_deg = 9.0
        emu.pdoaoff = 3  # a stale offset on the device: the tool must zero it before measuring
        emu.calkeys = {"ant_pair0.ch5.pdoa.offset": 50}
        t = feeder(emu, stop)
        try:
            p = procs.uwbf("uwb", "calibrate-offset", "--port", link, "--firmware", generation, "--samples", "300", "--write", "--save", "--timeout-s", "30")
            out, err = p.communicate(timeout=60)
        finally:
            stop.set()
            t.join(2)
        assert p.returncode == 0, err
        result = json.loads(out.strip().splitlines()[-1])
        assert result["n"] == 300 and result["pdoaoff_deg"] == 9
        assert result["median_deg"] == pytest.approx(9.0, abs=0.5)
        assert result["written"] and result["saved"]
        if generation == "1.0":
            assert emu.commands[:3] == ["STOP", "PDOAOFF 0", "INITF 4 2400 100"]
            assert emu.commands[-3:] == ["STOP", "PDOAOFF 9", "SAVE"]
            assert emu.pdoaoff == 9 and emu.saved["pdoaoff"] == 9
        else:
            q11 = round(math.radians(9) * 2048)
            assert emu.commands[:3] == ["STOP", "CALKEY ant_pair0.ch5.pdoa.offset 0", "INITF -CHAN=5 -BLOCK=100"]
            assert emu.commands[-3:] == ["STOP", f"CALKEY ant_pair0.ch5.pdoa.offset {q11}", "SAVE"]
            assert emu.saved["calkeys"]["ant_pair0.ch5.pdoa.offset"] == q11
        assert not emu.running


def test_calibrate_offset_fails_clearly_without_samples(tmp_path):
    link = str(tmp_path / "ttyUWB")
    with QorvoEmulator(link, "1.0"):
        p = subprocess.run(uwbf_cmd("uwb", "calibrate-offset", "--port", link, "--samples", "5", "--timeout-s", "1"), capture_output=True, text=True, timeout=30)
    assert p.returncode == 1 and "only 0 of 5 PDoA readings" in p.stderr
    p = subprocess.run(uwbf_cmd("uwb", "calibrate-offset", "--port", str(tmp_path / "absent")), capture_output=True, text=True, timeout=30)
    assert p.returncode == 1 and "cannot open" in p.stderr


@pytest.mark.skipif(not ROOT.is_dir(), reason="dataset not available")
def test_calibrate_offset_from_a_recording():
    f = ROOT / "PDOAOFF" / "pdoa_taratura__dist=275_pdoaoff=9.csv"
    p = subprocess.run(uwbf_cmd("uwb", "calibrate-offset", "--from-file", str(f)), capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["pdoaoff_deg"] == 9


@pytest.mark.skipif(not ROOT.is_dir(), reason="dataset not available")
def test_characterize_writes_calibrations_report_and_figures(tmp_path):
    out = tmp_path / "report"
    p = subprocess.run(uwbf_cmd("uwb", "characterize", str(ROOT), "--out", str(out)), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert set(summary["channels"]) == {"5", "9"}
    for c in (5, 9):
        cal = Calibration.load(out / f"calibration_ch{c}.json")
        assert cal.channel == c
        for h in summary["channels"][str(c)]["held_out"]:
            before, after = h["aoa_rms_deg"]
            assert after <= before + 0.05
    figs = sorted(f.name for f in out.glob("*.png"))
    for name in ("fig09_pdoaoff.png", "fig_clouds_ch5.png", "fig_clouds_ch9.png", "fig_distribution_ch9.png", "fig16_heights_ch9.png", "fig17_behind_ch9.png"):
        assert name in figs and (out / name).stat().st_size > 10_000
    md = (out / "report.md").read_text()
    assert "Leave-one-range-out" in md and "| 200 cm |" in md
    # bad input: a folder without recordings
    p = subprocess.run(uwbf_cmd("uwb", "characterize", str(tmp_path)), capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "misure_CH" in p.stderr
