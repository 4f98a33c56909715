"""`camnet configs list/copy`: the packaged configs (configs/ of the checkout, camnet.configs installed) listed,
copied out byte for byte with their relative paths, and nothing overwritten without --force."""

from __future__ import annotations

from pathlib import Path

from camnet.packaged import packaged_listing, packaged_names, packaged_root

REPO = Path(__file__).resolve().parents[2]


def _checkout_files() -> list[str]:
    root = REPO / "configs"
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".py", ".pyc"))


def test_the_listing_is_every_file_of_configs():
    assert packaged_listing() == _checkout_files()
    assert packaged_names("ptz") == sorted(p.stem for p in (REPO / "configs" / "ptz").glob("*.toml"))
    assert packaged_names("no-such-folder") == []


def test_list_prints_the_folder_and_every_file(cli):
    code, out, _ = cli(["configs", "list"])
    lines = out.splitlines()
    assert code == 0 and lines[0] == f"packaged configs in {packaged_root()}"
    assert [s.strip() for s in lines[1:]] == _checkout_files()


def test_copy_a_file_a_folder_and_everything(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = cli(["configs", "copy", "ptz/evi-d70.toml"])  # default: its name, here
    assert code == 0 and (tmp_path / "evi-d70.toml").read_bytes() == (REPO / "configs/ptz/evi-d70.toml").read_bytes()
    (tmp_path / "d").mkdir()
    assert cli(["configs", "copy", "radio.toml", "d"])[0] == 0  # into an existing directory
    assert (tmp_path / "d" / "radio.toml").read_bytes() == (REPO / "configs/radio.toml").read_bytes()
    assert cli(["configs", "copy", "radio.toml", "mine.toml"])[0] == 0  # to a file name
    assert (tmp_path / "mine.toml").is_file()

    code, out, _ = cli(["configs", "copy", "zenoh"])  # a folder: its files, in ./zenoh
    zenoh = sorted(p.name for p in (REPO / "configs" / "zenoh").iterdir())
    assert code == 0 and sorted(p.name for p in (tmp_path / "zenoh").iterdir()) == zenoh

    code, out, _ = cli(["configs", "copy", ".", "all"])
    copied = sorted(p.relative_to(tmp_path / "all").as_posix() for p in (tmp_path / "all").rglob("*") if p.is_file())
    assert code == 0 and copied == _checkout_files() and len(out.splitlines()) == len(copied)


def test_copy_refuses_to_overwrite_without_force_and_names_unknown_configs(cli, tmp_path):
    dest = tmp_path / "radio.toml"
    dest.write_text("# mine\n")
    code, _, err = cli(["configs", "copy", "radio.toml", str(dest)])
    assert code == 2 and "exists; give --force" in err and dest.read_text() == "# mine\n"
    assert cli(["configs", "copy", "radio.toml", str(dest), "--force"])[0] == 0
    assert dest.read_bytes() == (REPO / "configs" / "radio.toml").read_bytes()

    code, _, err = cli(["configs", "copy", "scenarios/nope.toml", str(tmp_path)])
    assert code == 2 and "no packaged config 'scenarios/nope.toml'" in err and "camnet configs list" in err
