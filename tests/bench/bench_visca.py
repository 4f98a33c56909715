"""Benchmark: Pan-tiltPosInq per second over the emulated serial link, against the link's limit.

The limit for one outstanding inquiry at a time is baud / (10 bits × (inquiry bytes + answer bytes)): at 9600
baud a 5-byte inquiry and an 11-byte answer (4-nibble pan) take 16 × 10 / 9600 = 16.7 ms, so 60 inquiries/s.
The baseline, measured in the same process against the same emulator, is a bare pyserial loop (write the
inquiry, read the answer): the ratio driver/baseline is the driver's own overhead.

Run: .venv/bin/python tests/bench/bench_visca.py [--reps 5] [--n 40]
"""

from __future__ import annotations

import argparse
import statistics
import time

import serial
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.emulator import ViscaEmulator
from camnet.drivers.ptz.profiles import load_profile
from camnet.drivers.ptz.visca_serial import ViscaPtz


def rate_driver(ptz: ViscaPtz, n: int) -> float:
    ptz.position()
    t0 = time.perf_counter()
    for _ in range(n):
        ptz.position()
    return n / (time.perf_counter() - t0)


def rate_raw(port: str, baud: int, answer_bytes: int, n: int) -> float:
    inq = codec.pan_tilt_position_inquiry(1)
    with serial.Serial(port, baud, timeout=1.0) as s:
        s.write(inq)
        s.read(answer_bytes)
        t0 = time.perf_counter()
        for _ in range(n):
            s.write(inq)
            got = s.read(answer_bytes)
            assert len(got) == answer_bytes and got[-1] == 0xFF, got
        return n / (time.perf_counter() - t0)


def bench(model: str, baud: int, spacing: str, reps: int, n: int) -> None:
    prof = load_profile(model)
    answer = 3 + prof.pan_nibbles + 4
    limit = baud / (10 * (5 + answer))
    with ViscaEmulator(prof, baud=baud, processing_latency_s=0.0) as emu:
        raw = [rate_raw(emu.port, baud, answer, n) for _ in range(reps)]
        kw = {} if spacing == "profile" else {"inquiry_spacing_s": 0.0, "command_spacing_s": 0.0}
        with ViscaPtz(emu.port, prof, baud=baud, **kw) as ptz:
            drv = [rate_driver(ptz, n) for _ in range(reps)]
            assert ptz.stats.timeouts == 0 and ptz.stats.garbled == 0
    r_med, d_med = statistics.median(raw), statistics.median(drv)
    sp = f"{prof.inquiry_spacing_s * 1000:.0f} ms" if spacing == "profile" else "0 ms"
    print(
        f"{model:13s} {baud:6d} baud  {5 + answer:2d} B/round trip  spacing {sp:>6s}  "
        f"link limit {limit:6.1f}/s  "
        f"raw pyserial {r_med:6.1f}/s ({r_med / limit:.3f})  driver {d_med:6.1f}/s ({d_med / limit:.3f} of "
        f"limit, {d_med / r_med:.3f} of raw)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5, help="repetitions per configuration (medians are quoted)")
    ap.add_argument("--n", type=int, default=40, help="inquiries per repetition")
    a = ap.parse_args()
    print(f"Pan-tiltPosInq rate, medians of {a.reps} runs of {a.n} inquiries (emulator processing latency 0)")
    bench("evi-d70", 9600, "none", a.reps, a.n)
    bench("brc-h700", 9600, "none", a.reps, a.n)
    bench("evi-d70", 38400, "none", a.reps, a.n)
    bench("evi-d70", 9600, "profile", a.reps, a.n)


if __name__ == "__main__":
    main()
