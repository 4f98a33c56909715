"""The online calibration brain (paper 000): p2p and cluster nodes, pure, composed of parts (online.py).

`make_node(node_id, camera, config, rng)` builds the node of `config.approach`; `restore_node(snapshot)` rebuilds
one from `node.snapshot()`. The paper's baselines (faithful, cluster-faithful, offline, centralized) are the
simulator's (camnet.sim.baselines).
"""

from __future__ import annotations

import numpy as np

from camnet.errors import ConfigError
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import SNAPSHOT_FORMAT, CalibrationBrain
from camnet.node.config import NodeConfig


def node_class(approach: str) -> type:
    if approach == "p2p":
        from camnet.node.p2p import P2PNode

        return P2PNode
    if approach == "cluster":
        from camnet.node.cluster import ClusterNode

        return ClusterNode
    raise ConfigError(f"unknown approach {approach!r}; the node's approaches are p2p and cluster")


def make_node(node_id: int, camera: PinholeCamera, config: NodeConfig, rng: np.random.Generator) -> CalibrationBrain:
    return node_class(config.approach)(node_id, camera, config, rng)


def restore_node(d: dict) -> CalibrationBrain:
    if not isinstance(d, dict) or d.get("format") != SNAPSHOT_FORMAT:
        raise ConfigError(f"not a calibration node's state (expected format {SNAPSHOT_FORMAT!r}, found "
                          f"{d.get('format') if isinstance(d, dict) else type(d).__name__!r})")
    return node_class(d.get("approach", ""))._restore_snapshot(d)
