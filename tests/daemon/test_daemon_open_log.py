"""The daemon's append-only logs after a kill: a partial last row is cut, found from the end of the file."""

from __future__ import annotations

from camnet.daemon_devices import open_log


def test_a_partial_last_row_longer_than_a_block_is_cut_and_whole_rows_kept(tmp_path):
    p = tmp_path / "observations.csv"
    rows = "".join(f"{i},1.0,2.0\n" for i in range(20000))  # ~250 kB of whole rows
    p.write_text("t,u,v\n" + rows + "9" * 70000)  # a cut row longer than the 64 kB read back at a time
    f = open_log(p, "t,u,v\n")
    f.write("20000,3.0,4.0\n")
    f.close()
    text = p.read_text()
    assert text == "t,u,v\n" + rows + "20000,3.0,4.0\n"


def test_a_file_of_one_cut_row_starts_again_with_its_header(tmp_path):
    p = tmp_path / "track.csv"
    p.write_text("12,0.5")
    f = open_log(p, "t,x\n")
    f.close()
    assert p.read_text() == "t,x\n"


def test_a_whole_log_is_left_as_it_is(tmp_path):
    p = tmp_path / "observations.csv"
    p.write_text("t,u\n1,2\n")
    open_log(p, "t,u\n").close()
    assert p.read_text() == "t,u\n1,2\n"
