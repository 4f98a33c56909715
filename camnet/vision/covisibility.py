"""The vision graph from wand co-visibility: a second source of the vision graph, beside feature matching.

Two cameras are neighbours when they saw both of the wand's LEDs in the same frames, at least `min_shared_frames`
of them. Frames are the observation rows' timestamps grouped within `sync_tolerance_s` (calib.formats.group_frames),
as the central solve groups them (calib/solve.py); a row counts when both of its LEDs were seen, as the solve's
camera graph counts two-LED frames. The default of 8 frames is the solve's own `SolveOptions.min_shared_frames`:
the frames a pair needs for its relative pose (eight correspondences), so an edge here is a pair the wand could
calibrate together.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from camnet.calib.formats import Observations, camera_sort_key, group_frames
from camnet.errors import InputError

MIN_SHARED_FRAMES = 8


def wand_vision_graph(obs: Observations, *, min_shared_frames: int = MIN_SHARED_FRAMES,
                      sync_tolerance_s: float = 1e-3) -> dict[tuple[str, str], int]:
    """{(camera a, camera b): two-LED frames both saw} for the pairs with at least `min_shared_frames` of them;
    a < b in camnet's camera order (integers numerically), the dict sorted by pair."""
    if isinstance(min_shared_frames, bool) or not isinstance(min_shared_frames, int) or min_shared_frames < 1:
        raise InputError(f"min_shared_frames must be an integer ≥ 1, found {min_shared_frames!r}")
    if not sync_tolerance_s >= 0:
        raise InputError(f"sync_tolerance_s must be ≥ 0, found {sync_tolerance_s!r}")
    ids = obs.camera_ids
    if len(obs) == 0:
        return {}
    both = np.isfinite(obs.uv1).all(axis=1) & np.isfinite(obs.uv2).all(axis=1)
    frame = group_frames(obs.timestamp, sync_tolerance_s)
    index = {c: k for k, c in enumerate(ids)}
    cam = np.array([index[str(c)] for c in obs.camera_id], dtype=np.int64)
    # cameras × frames incidence (a camera's duplicate rows in one frame count once); B Bᵀ counts shared frames
    B = sparse.csr_matrix((np.ones(int(both.sum())), (cam[both], frame[both])),
                          shape=(len(ids), int(frame.max()) + 1))
    B.sum_duplicates()
    B.data[:] = 1.0
    shared = (B @ B.T).tocoo()
    out = {}
    for a, b, count in zip(shared.row, shared.col, shared.data, strict=True):
        if a < b and count >= min_shared_frames:
            out[(ids[a], ids[b])] = int(round(count))
    return dict(sorted(out.items(), key=lambda kv: (camera_sort_key(kv[0][0]), camera_sort_key(kv[0][1]))))
