"""`camnet graph ...`: the vision graph from feature digests (docs/vision_graph.md).

`camnet graph digest IMAGE` writes one camera's digest. The vision graph of many images (`camnet graph build`)
joins this group as a second command calling its own run_* function.
"""

from __future__ import annotations

from pathlib import Path

import typer

NAME = "graph"
app = typer.Typer(
    help="The vision graph: which cameras see the same scene, found by exchanging compact feature digests "
    "(SIFT features chosen strong and spread, PCA-compressed; paper 001 §III). See docs/vision_graph.md.",
    no_args_is_help=True,
)

# The defaults of camnet.vision.digest.DigestOptions, repeated so `--help` needs no NumPy (a test keeps them equal)
DEFAULT_FEATURES = 256
DEFAULT_DIMS = 24
DEFAULT_CELLS = 16


def run_digest(image: Path, output: Path | None, *, n_features: int = DEFAULT_FEATURES, n_dims: int = DEFAULT_DIMS,
               n_cells: int = DEFAULT_CELLS, sender: int = 0, max_detected: int = 0) -> str:
    """Read IMAGE (any format OpenCV reads, as grey), write its digest's wire bytes to OUTPUT (default: IMAGE with
    the suffix .digest) and say what was written."""
    import time

    import cv2

    from camnet import wire
    from camnet.errors import InputError
    from camnet.vision.digest import DigestOptions, build_digest, extract_features

    for flag, value, lo, hi in (("--features", n_features, 1, 0xFFFF), ("--dims", n_dims, 1, 128),
                                ("--cells", n_cells, 1, n_features), ("--sender", sender, 0, 0xFFFF)):
        if not lo <= value <= hi:
            raise InputError(f"{flag} must be in {lo}..{hi}, found {value}")
    options = DigestOptions(n_features=n_features, n_dims=n_dims, n_cells=n_cells, max_detected=max_detected)
    if not image.is_file():
        raise InputError(f"image {image} does not exist" if not image.exists() else f"{image} is not a file")
    grey = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise InputError(f"cannot read {image} as an image (OpenCV reads PNG, JPEG, TIFF, BMP, PGM, ...)")
    t0 = time.perf_counter()
    features = extract_features(grey, max_detected=options.max_detected, strength=options.strength)
    digest = build_digest(features, options, sender=sender)
    elapsed_s = time.perf_counter() - t0
    data = wire.encode(digest)
    output = output if output is not None else image.with_suffix(".digest")
    try:
        output.write_bytes(data)
    except OSError as e:
        raise InputError(f"cannot write {output}: {e.strerror or e}") from None
    h, w = grey.shape
    short = "" if digest.n_features == min(n_features, len(features)) else " (fewer distinct positions)"
    return (f"wrote {output}: {len(data)} bytes ({8 * len(data)} bits), {digest.n_features} of {len(features)} "
            f"SIFT features kept{short} (M={n_features}, K={n_dims}, c={n_cells}), {w}x{h} px image, "
            f"{1e3 * elapsed_s:.0f} ms")


@app.command("digest")
def digest_cmd(
    image: Path = typer.Argument(..., help="The camera's image (PNG, JPEG, ...; read as grey)."),
    output: Path = typer.Option(None, "--output", "-o", help="Digest file to write: the wire message's bytes "
                                "(default: IMAGE with the suffix .digest)."),
    features: int = typer.Option(DEFAULT_FEATURES, "--features", help="M: features in the digest (the k-d tree "
                                 "keeps the strongest M/c of each cell)."),
    dims: int = typer.Option(DEFAULT_DIMS, "--dims", help="K: principal components per descriptor (1-128)."),
    cells: int = typer.Option(DEFAULT_CELLS, "--cells", help="c: k-d tree cells that spread the features over "
                              "the image."),
    sender: int = typer.Option(0, "--sender", help="Node id written in the digest (u16)."),
    max_detected: int = typer.Option(0, "--max-detected", help="Keep at most this many SIFT features (0: all)."),
) -> None:
    """Write IMAGE's feature digest and print its size in bytes and the features it keeps.

    The digest's length is fixed by M and K: L = 143 + 132 K + M (K + 4) bytes (docs/vision_graph.md has the byte
    layout). Example: camnet graph digest cam3.png -o cam3.digest --features 128 --dims 16
    """
    typer.echo(run_digest(image, output, n_features=features, n_dims=dims, n_cells=cells, sender=sender,
                          max_detected=max_detected))
