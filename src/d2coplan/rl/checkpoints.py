"""The RL files: the imitation start (``planner.pt``, or a run dir with its ``dmp.pt``) and
``rl_planner.pt`` (the fine-tuned network, with its DMP when it had one)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from ..nn.checkpoint import load_state_dict_checked, read_checkpoint, write_checkpoint
from ..nn.dmp import DMP
from ..nn.model import D2CoPlan
from ..planners import load_planner
from ..regimes.run import DMP_FILE, PLANNER_FILE
from ..world import WorldConfig
from .actor import D2CoPlanNet


def load_imitation(
    path: str | Path, world: WorldConfig, trusted_modules: Iterable[str] = ()
) -> D2CoPlan:
    """The imitation D2CoPlan of a ``planner.pt`` (world fields checked like the planner loader)."""

    return load_planner(path, world, trusted_modules)


def imitation_files(
    checkpoint: str | Path | None, dmp_checkpoint: str | Path | None, world: WorldConfig
) -> tuple[Path | None, Path | None]:
    """``(planner.pt, dmp.pt or None)``: ``checkpoint`` is a ``planner.pt`` or a run directory
    (a regime run's holds ``planner.pt`` and ``dmp.pt``; its ``dmp.pt`` is used for moving targets
    unless ``dmp_checkpoint`` names another). Raises before any work when a file is missing or a
    DMP is asked for static targets."""

    planner = Path(checkpoint) if checkpoint else None
    dmp = Path(dmp_checkpoint) if dmp_checkpoint else None
    if planner is not None and planner.is_dir():
        run = planner
        planner = run / PLANNER_FILE
        if dmp is None and world.moving and (run / DMP_FILE).is_file():
            dmp = run / DMP_FILE
    for name, f in (("checkpoint", planner), ("dmp_checkpoint", dmp)):
        if f is not None and not f.is_file():
            raise FileNotFoundError(f"{name}={f} does not exist (a .pt file or a run directory)")
    if dmp is not None and not world.moving:
        raise ValueError(
            f"dmp_checkpoint={dmp}: a DMP predicts moving targets; set world.moving=true or drop it"
        )
    return planner, dmp


def load_rl_planner(path: str | Path) -> tuple[D2CoPlanNet, dict]:
    """``(D2CoPlanNet, extra)`` of an ``rl_planner.pt`` (extra holds ``covered_once``, world...);
    with the DMP it was fine-tuned behind, when it had one."""

    ck = read_checkpoint(path, "rl_planner")
    model = D2CoPlan.from_spec(ck["spec"])
    extra, state = ck["extra"], dict(ck["state"])
    dmp_state = {k[4:]: state.pop(k) for k in list(state) if k.startswith("dmp.")}
    load_state_dict_checked(model, state, source=f"checkpoint {path}")
    dmp, world = None, None
    if extra.get("dmp_spec") is not None:
        dmp = DMP.from_spec(extra["dmp_spec"], source=f"checkpoint {path}")
        load_state_dict_checked(dmp, dmp_state, source=f"checkpoint {path} (its DMP)")
        world = WorldConfig.from_dict(extra["world"])
    reach = bool(extra.get("dmp_reach", False))  # written since the reach mask (earlier: none)
    net = D2CoPlanNet(
        model.eval(), bool(extra["covered_channel"]), dmp=dmp, world=world, reach=reach
    )
    return net.eval(), extra


def save_rl_planner(path: Path, net: D2CoPlanNet, extra: dict) -> Path:
    """Write the actor's network (and its DMP, keys ``dmp.*``) as an ``rl_planner`` checkpoint."""
    state = {k: v.detach().cpu() for k, v in net.model.state_dict().items()}
    extra = {
        **extra,
        "covered_channel": net.covered_channel,
        "dmp_spec": None,
        "dmp_reach": net.reach,
    }
    if net.dmp is not None:
        state |= {f"dmp.{k}": v.detach().cpu() for k, v in net.dmp.state_dict().items()}
        extra["dmp_spec"] = net.dmp.spec
    return write_checkpoint(path, "rl_planner", state, net.model.spec, extra)
