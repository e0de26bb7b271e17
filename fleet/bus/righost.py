"""The rig-host file of ``fleet rig --host FILE``: the vehicles one rig process flies.

Example::

    vehicles:
      - id: heli1
        vehicle: tandem3dof          # vehicle type
        params: liu2006              # shipped parameter set or YAML file (default: the type's default set)
        driver: sim                  # fleet rig --driver NAME (default: the simulated truth plant)
      - id: heli2
        vehicle: tandem3dof
        params: heli2-params.yaml    # relative paths are relative to this file
        driver: quanser
        rig_config: heli2-rig.yaml   # --rig-config of that vehicle (safety, and the board for quanser)

Everything is validated before the process joins the bus (:func:`load_rig_host`): every error
names the file and the YAML path (``vehicles[1].driver``) or the vehicle id.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator

from ..config import ConfigError, load
from ..config.base import Spec
from .drivers.registry import SIMULATION, driver_names
from .keys import KeyNameError, check_vehicle


class HostedRig(Spec):
    """One vehicle of a rig host."""

    id: str = Field(description="vehicle id in the experiment's fleet (e.g. heli2)")
    vehicle: str = Field(description="vehicle type (fleet model --list)")
    params: str | None = Field(None, description="parameter set: shipped name or YAML file")
    driver: str = Field(SIMULATION, description="rig driver (fleet.bus.drivers.registry)")
    rig_config: str | None = Field(None, description="rig configuration file (safety; board settings for quanser)")

    @field_validator("driver")
    @classmethod
    def _known_driver(cls, v: str) -> str:
        if v not in driver_names():
            raise ValueError(f"unknown driver {v!r}; known: {', '.join(driver_names())}")
        return v

    @field_validator("id")
    @classmethod
    def _vehicle_name(cls, v: str) -> str:
        try:
            return check_vehicle(v)
        except KeyNameError as exc:
            raise ValueError(str(exc)) from None


class RigHostFile(Spec):
    """A rig-host file: the vehicles one rig process flies (each at most once)."""

    vehicles: Annotated[list[HostedRig], Field(min_length=1, max_length=100)]

    @field_validator("vehicles")
    @classmethod
    def _unique(cls, v: list[HostedRig]) -> list[HostedRig]:
        ids = [r.id for r in v]
        twice = sorted({i for i in ids if ids.count(i) > 1})
        if twice:
            raise ValueError(f"each vehicle at most once ({', '.join(twice)} more than once)")
        return v


def load_rig_host(path: str | Path) -> list[HostedRig]:
    """The vehicles of a rig-host file, relative file names resolved against its folder."""
    host, _ = load(RigHostFile, path, "rig-host file")
    base = Path(path).parent

    def resolved(name: str | None) -> str | None:
        """A file next to the rig-host file, else the name as given (a shipped parameter set, a path)."""
        return str(base / name) if name is not None and (base / name).is_file() else name

    rigs = [r.model_copy(update={"params": resolved(r.params), "rig_config": resolved(r.rig_config)})
            for r in host.vehicles]
    for i, r in enumerate(rigs):
        if r.rig_config is not None and not Path(r.rig_config).is_file():
            raise ConfigError(f"{path}: vehicles[{i}].rig_config: no file {r.rig_config} (vehicle {r.id})")
    return rigs
