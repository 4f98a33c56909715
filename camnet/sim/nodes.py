"""The nodes the simulator runs: the product's approaches (camnet.node) and the paper's baselines
(camnet.sim.baselines), built from one set of overrides."""

from __future__ import annotations

import numpy as np

from camnet.errors import ConfigError
from camnet.geometry.camera import PinholeCamera
from camnet.node import make_node
from camnet.node.base import CalibrationBrain
from camnet.node.config import APPROACHES, NodeConfig
from camnet.sim.baselines import BASELINES, BaselineConfig

SIM_APPROACHES = APPROACHES + BASELINES
_BASE_APPROACH = {"faithful": "p2p", "offline": "p2p", "centralized": "p2p", "cluster-faithful": "cluster"}


def sim_configs(approach: str, overrides: dict) -> tuple[NodeConfig, BaselineConfig]:
    """The node's and the baselines' parameters from dotted overrides (`factors.epoch_s`, `baseline.sink`)."""
    if approach not in SIM_APPROACHES:
        raise ConfigError(f"approach must be one of {', '.join(SIM_APPROACHES)}, found {approach!r}",
                          where="--approach")
    node_kw = {k: v for k, v in overrides.items() if not k.startswith("baseline.")}
    base_kw = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("baseline.")}
    return NodeConfig.build(_BASE_APPROACH.get(approach, approach), **node_kw), BaselineConfig.build(base_kw)


def make_sim_node(approach: str, node_id: int, camera: PinholeCamera, config: NodeConfig, baseline: BaselineConfig,
                  rng: np.random.Generator, intrinsics: dict[int, PinholeCamera] | None = None,
                  ids: list[str] | None = None) -> CalibrationBrain:
    if approach in APPROACHES:
        return make_node(node_id, camera, config, rng)
    if approach == "faithful":
        from camnet.sim.baselines.faithful import FaithfulNode

        return FaithfulNode(node_id, camera, config, baseline, rng)
    if approach == "cluster-faithful":
        from camnet.sim.baselines.cluster_faithful import ClusterFaithfulNode

        return ClusterFaithfulNode(node_id, camera, config, baseline, rng)
    if approach == "offline":
        from camnet.sim.baselines.offline import OfflineNode

        return OfflineNode(node_id, camera, config, baseline, rng)
    from camnet.sim.baselines.centralized import CentralizedNode

    return CentralizedNode(node_id, camera, config, baseline, rng, intrinsics=intrinsics, ids=ids)


def restore_sim_node(snapshot: dict) -> CalibrationBrain:
    """Any simulated node from its snapshot (the product's, or a baseline's)."""
    approach = snapshot.get("approach")
    if approach in APPROACHES:
        from camnet.node import restore_node

        return restore_node(snapshot)
    return _baseline_class(approach).restore(snapshot)


def _baseline_class(approach: str) -> type:
    if approach == "faithful":
        from camnet.sim.baselines.faithful import FaithfulNode

        return FaithfulNode
    if approach == "cluster-faithful":
        from camnet.sim.baselines.cluster_faithful import ClusterFaithfulNode

        return ClusterFaithfulNode
    if approach == "offline":
        from camnet.sim.baselines.offline import OfflineNode

        return OfflineNode
    if approach == "centralized":
        from camnet.sim.baselines.centralized import CentralizedNode

        return CentralizedNode
    raise ConfigError(f"not a simulated node's snapshot (approach {approach!r})")
