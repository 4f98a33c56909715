"""`camnet ptz ...` end to end: the emulator as a subprocess printing its pty path, commands against it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.fixture
def emulator_process():
    """`camnet ptz emulate` in a subprocess (as a person would start it); yields the printed pty path."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "camnet",
            "ptz",
            "emulate",
            "--model",
            "evi-d70",
            "--time-scale",
            "20",
            "--duration-s",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), (port, proc.stderr.read() if proc.poll() is not None else "")
        assert "evi-d70 emulator" in proc.stdout.readline()
        yield port
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        finally:
            proc.stdout.close()
            proc.stderr.close()
    assert proc.returncode == 0


def test_cli_against_the_emulator_process(emulator_process, cli):
    port = emulator_process
    base = ["--port", port, "--model", "evi-d70"]
    code, out, _ = cli(["ptz", "info", *base])
    assert code == 0 and "vendor 0020 model 040E" in out and "power on" in out
    code, out, _ = cli(["ptz", "goto", *base, "--pan-deg", "30", "--tilt-deg", "-10", "--hfov-deg", "20"])
    assert code == 0 and "at pan +30.000 deg, tilt -9.975 deg" in out
    code, out, _ = cli(["ptz", "where", *base, "--json"])
    d = json.loads(out)
    assert d["pan_deg"] == pytest.approx(30.0) and d["hfov_deg"] == pytest.approx(20.0, abs=0.05)
    code, out, _ = cli(["ptz", "zoom", *base, "--units", "0"])
    assert code == 0 and "HFOV 48.00 deg" in out
    code, out, _ = cli(["ptz", "stop", *base])
    assert code == 0 and "stopped near pan +30.000" in out
    code, out, _ = cli(["ptz", "home", *base])
    assert code == 0 and "home after" in out
    code, out, _ = cli(["ptz", "where", *base])
    assert "pan +0.000 deg (0), tilt +0.000 deg (0)" in out


def test_cli_bad_input_is_one_line_errors(tmp_path, cli):
    code, _, err = cli(["ptz", "where", "--port", "/dev/nonexistent-visca"])
    assert code == 2 and "cannot open VISCA port '/dev/nonexistent-visca'" in err and "Traceback" not in err
    code, _, err = cli(["ptz", "info", "--port", "loop://", "--model", "evi-d99"])
    assert code == 2 and "--model: unknown PTZ model 'evi-d99'" in err
    code, _, err = cli(
        [
            "ptz",
            "goto",
            "--port",
            "loop://",
            "--pan-deg",
            "0",
            "--tilt-deg",
            "0",
            "--zoom",
            "1",
            "--hfov-deg",
            "3",
        ],
    )
    assert code == 2 and "--zoom or --hfov-deg, not both" in err
    code, _, err = cli(["ptz", "goto", "--port", "loop://", "--pan-deg", "400", "--tilt-deg", "0"])
    assert code == 2 and "--pan-deg: pan 400.0 deg outside" in err


def test_cli_models(cli):
    code, out, _ = cli(["ptz", "models"])
    assert code == 0 and "evi-d70" in out and "brc-h700" in out and "ptzoptics-g2" in out


def test_info_with_an_address_queries_and_prints_that_camera_of_the_chain(make_chain, cli):
    port = make_chain("evi-d70", "ptzoptics-g2")  # camera 1 reports vendor 0020, camera 2 vendor 0001
    code, out, err = cli(["ptz", "info", "--port", port, "--model", "ptzoptics-g2", "--address", "2"])
    assert code == 0, err
    assert "vendor 0001 model 0513" in out and "camera 2" in out
    code, out, err = cli(["ptz", "info", "--port", port, "--address", "1"])
    assert code == 0 and "vendor 0020 model 040E" in out and "camera 1" in out, err


def test_info_for_an_address_beyond_the_chain_names_the_cameras_found(make_head, cli):
    emu, _ = make_head("evi-d70", driver=False)
    code, _, err = cli(["ptz", "info", "--port", emu.port, "--address", "2"])
    assert code == 2
    assert f"no camera 2 on {emu.port}" in err and "1 camera" in err and "88 30 02 ff" in err


def test_an_echoed_address_set_says_echo_no_camera_on_the_line(echo_adapter, cli):
    code, _, err = cli(["ptz", "info", "--port", echo_adapter])
    assert code == 2
    assert "echo, no camera on the line" in err and "88 30 01 ff" in err and echo_adapter in err


def test_an_echoed_inquiry_reports_the_bytes_that_arrived(echo_adapter, cli):
    code, _, err = cli(["ptz", "info", "--port", echo_adapter, "--no-boot"])
    assert code == 2
    assert "CAM_VersionInq" in err and "received 81 09 00 02 ff" in err and "echo, no camera on the line" in err


def test_info_warns_when_the_camera_does_not_fit_the_profile_and_names_the_one_that_does(make_head, cli):
    emu, _ = make_head("brc-h700", driver=False)  # the default --model is evi-d70
    code, out, err = cli(["ptz", "info", "--port", emu.port])
    assert code == 0 and "vendor 0001 model 0410" in out
    assert "warning: camera 1" in err and "does not fit profile evi-d70" in err
    assert "5-nibble pan" in err and "fit its answers: brc-h700" in err
    assert "no profile known for vendor 0001 (Sony) model 0410" in err


def test_info_warns_when_the_vendor_id_contradicts_the_profile(make_head, tmp_path, cli):
    from camnet.packaged import packaged_file

    # an EVI-D70-like head that reports BirdDog's vendor id (visca.md §1.1)
    text = packaged_file("ptz", "evi-d70.toml").read_text().replace("vendor_id = 0x0020", "vendor_id = 0x0109")
    (tmp_path / "birddog.toml").write_text(text.replace('name = "evi-d70"', 'name = "birddog-like"'))
    emu, _ = make_head(str(tmp_path / "birddog.toml"), driver=False)
    code, out, err = cli(["ptz", "info", "--port", emu.port, "--model", "evi-d70"])
    assert code == 0 and "vendor 0109 model 040E" in out
    assert "vendor 0109 (BirdDog)" in err and "does not fit profile evi-d70" in err
    assert "no profile known for vendor 0109 (BirdDog) model 040E" in err


def test_goto_with_the_wrong_model_names_the_model_and_the_profile_that_fits(make_head, cli):
    emu, _ = make_head("brc-h700", driver=False)
    code, _, err = cli(["ptz", "goto", "--port", emu.port, "--pan-deg", "10", "--tilt-deg", "5"])
    assert code == 2 and "Traceback" not in err
    assert "syntax error" in err and "90 60 02 ff" in err
    assert "does not fit profile evi-d70" in err and "fit its answers: brc-h700" in err and "--model brc-h700" in err
