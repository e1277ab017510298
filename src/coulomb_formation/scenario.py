"""Scenario files: schema, loading, ``--set`` overrides and the built-in scenarios.

A scenario is a TOML document validated by the pydantic models below; unknown keys are errors.
Every validation failure is raised as `ScenarioError`, whose message names the dotted key path.

    >>> from coulomb_formation.scenario import load_scenario
    >>> sc = load_scenario("paper", overrides=["controller.disturbance_known=false"])
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
import tomli_w
from pydantic import BaseModel, ConfigDict, Field

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA, GEO_MEAN_MOTION, MU_EARTH


class ScenarioError(ValueError):
    """A scenario (file, built-in name or override) that cannot be used; the message says why."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class Orbit(_Section):
    """Circular reference orbit: mean_motion, or radius_m (then W = sqrt(MU_EARTH / r^3))."""

    mean_motion: PositiveFinite = Field(GEO_MEAN_MOTION, description="rad/s")
    radius_m: PositiveFinite | None = Field(
        None, description="orbit radius, m; alternative to mean_motion (mu = 3.986004418e14)"
    )

    @pydantic.model_validator(mode="after")
    def _mean_motion_from_radius(self) -> Orbit:
        if self.radius_m is None:
            return self
        w = math.sqrt(MU_EARTH / self.radius_m**3)
        if "mean_motion" in self.model_fields_set and not math.isclose(
            self.mean_motion, w, rel_tol=1e-9
        ):
            raise ValueError(
                f"give mean_motion or radius_m, not both (radius_m = {self.radius_m:g} m means "
                f"mean_motion = {w:.10g} rad/s, not {self.mean_motion:.10g})"
            )
        object.__setattr__(self, "mean_motion", w)  # no re-validation loop
        return self


class Physics(_Section):
    coulomb_constant: PositiveFinite = Field(COULOMB_CONSTANT_CODATA, description="N m^2/C^2")
    debye_length_m: Annotated[float, Field(gt=0, allow_inf_nan=True)] = Field(
        math.inf, description="Debye length, m; inf = vacuum"
    )

    @pydantic.field_validator("debye_length_m")
    @classmethod
    def _not_nan(cls, v: float) -> float:
        if math.isnan(v):
            raise ValueError("must be a positive number or inf (vacuum), not nan")
        return v


class Formation(_Section):
    model: Literal["collinear", "cartesian"] = Field(
        "collinear",
        description="collinear: the paper's reduced model; cartesian: N free craft (truth model)",
    )
    mass_kg: PositiveFinite = Field(100.0, description="mass of each craft, kg")
    radius_m: PositiveFinite = Field(1.0, description="radius of each craft's sphere, m")
    max_potential_V: Annotated[float, Field(gt=0)] = Field(
        math.inf, description="largest |sphere potential|, V; inf = no limit"
    )
    gravity: Literal["exact", "linear"] = Field(
        "exact",
        description="cartesian model: exact two-body or linear (Clohessy-Wiltshire) gravity",
    )


Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class Craft(_Section):
    """One craft of the cartesian model: Hill-frame state relative to the rotating frame."""

    position_m: Vec3
    velocity_mps: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass_kg: PositiveFinite | None = Field(None, description="kg; default formation.mass_kg")
    radius_m: PositiveFinite | None = Field(None, description="m; default formation.radius_m")


class ReducedState(_Section):
    """theta, psi (rad), l12, l23 (m) and their rates."""

    theta: Finite = 0.0
    psi: Finite = 0.0
    l12: PositiveFinite = 40.0
    l23: PositiveFinite = 30.0
    theta_dot: Finite = 0.0
    psi_dot: Finite = 0.0
    l12_dot: Finite = 0.0
    l23_dot: Finite = 0.0

    def as_list(self) -> list[float]:
        return [getattr(self, k) for k in type(self).model_fields]


class Target(_Section):
    """The static target configuration X_d."""

    theta: Finite = 0.0
    psi: Finite = 0.0
    l12: PositiveFinite = 40.0
    l23: PositiveFinite = 30.0

    def as_list(self) -> list[float]:
        return [self.theta, self.psi, self.l12, self.l23]


class Controller(BaseModel):
    """``name`` of a registered controller; the other keys are that controller's settings."""

    model_config = ConfigDict(extra="allow")
    name: str = "paper-smc"
    sample_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="zero-order-hold sampling period of the controller, s; 0 = continuous"
    )

    def settings(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class PaperDisturbanceSpec(_Section):
    kind: Literal["paper"] = "paper"
    a1: Finite = Field(1.76e-6, description="amplitude on l12, m/s^2")
    w1: Finite = Field(1.3905e-5, description="rad/s")
    a2: Finite = Field(2.33e-6, description="amplitude on l23, m/s^2")
    w2: Finite = Field(3.4327e-5, description="rad/s")


class NoDisturbanceSpec(_Section):
    kind: Literal["none"] = "none"


DisturbanceSpec = Annotated[PaperDisturbanceSpec | NoDisturbanceSpec, Field(discriminator="kind")]


class Solver(_Section):
    """Integrator settings (diffrax). Defaults chosen by benchmarks/solvers.py."""

    method: Literal["tsit5", "dopri5", "dopri8", "kvaerno5"] = "tsit5"
    rtol: PositiveFinite = 1e-9
    atol: PositiveFinite = 1e-12
    max_steps: Annotated[int, Field(gt=0)] = 200_000


class UniformDispersion(_Section):
    """Uniform on [low, high)."""

    dist: Literal["uniform"]
    low: Finite
    high: Finite

    @pydantic.model_validator(mode="after")
    def _ordered(self) -> UniformDispersion:
        if not self.high > self.low:
            raise ValueError("high must be greater than low")
        return self


class NormalDispersion(_Section):
    """Normal (Gaussian) with mean and standard deviation std >= 0."""

    dist: Literal["normal"]
    mean: Finite
    std: Annotated[float, Field(ge=0, allow_inf_nan=False)]


Dispersion = Annotated[UniformDispersion | NormalDispersion, Field(discriminator="dist")]

#: Keys that select code rather than numbers: dispersing them would change the compiled program.
_STRUCTURAL_KEYS = (
    "name",
    "description",
    "duration_h",
    "output_dt_s",
    "solver",
    "campaign",
    "dispersions",
    "formation.model",
    "controller.name",
    "disturbance.kind",
)


class Campaign(_Section):
    """Monte Carlo settings (campaign.py). Defaults chosen by benchmarks/montecarlo.py.

    ``integrator = "fixed"``: explicit Runge-Kutta ``method`` on a fixed time grid shared by all
    runs of a batch (no lockstep waste under vmap): steps of ``start_dt_s`` for the first
    ``start_s`` (the initial transient of the boundary layer), then ``dt_s`` (None: 90 % of the
    method's explicit stability limit for the nominal closed loop). ``"adaptive"``: the
    scenario's ``[solver]`` (diffrax PID step control), vmapped.
    Success (campaign-report): at the end |l12 - l12_d|, |l23 - l23_d| <= length_tol_m and
    |theta - theta_d|, |psi - psi_d| <= angle_tol_rad.
    """

    integrator: Literal["fixed", "adaptive"] = "fixed"
    method: Literal["bosh3", "tsit5", "dopri5", "ralston", "heun"] = "bosh3"
    dt_s: PositiveFinite | None = None
    start_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1200.0
    start_dt_s: PositiveFinite = 1.0
    batch_size: Annotated[int, Field(gt=0)] = 500
    length_tol_m: PositiveFinite = 0.01
    angle_tol_rad: PositiveFinite = 0.01


class Scenario(_Section):
    name: str
    description: str = ""
    duration_h: PositiveFinite
    output_dt_s: PositiveFinite = 60.0
    orbit: Orbit = Orbit()
    physics: Physics = Physics()
    formation: Formation = Formation()
    initial: ReducedState = ReducedState()
    target: Target = Target()
    controller: Controller = Controller()
    disturbance: DisturbanceSpec = NoDisturbanceSpec()
    solver: Solver = Solver()
    campaign: Campaign = Campaign()
    dispersions: dict[str, Dispersion] = Field(
        default_factory=dict, description="Monte Carlo dispersions by dotted key (campaign.py)"
    )
    craft: list[Craft] = Field(
        default_factory=list,
        description="cartesian model: [[craft]] tables; none = three craft placed from [initial]",
    )

    @property
    def n_craft(self) -> int:
        return len(self.craft) or 3

    @pydantic.model_validator(mode="after")
    def _controller_settings(self) -> Scenario:
        from coulomb_formation.control import get_controller

        try:
            entry = get_controller(self.controller.name)
        except KeyError as exc:
            raise ValueError(f"controller.name: {exc.args[0]}") from None
        try:
            entry.settings_model.model_validate(self.controller.settings())
        except pydantic.ValidationError as exc:
            raise ValueError(_format_errors(exc, prefix="controller")) from None
        sample = self.controller.sample_s
        if sample > 0:
            for key, value in (
                ("output_dt_s", self.output_dt_s),
                ("duration_h", self.duration_h * 3600.0),
            ):
                if abs(value / sample - round(value / sample)) > 1e-9 * value / sample:
                    raise ValueError(
                        f"controller.sample_s: {key} ({value:g} s) must be a whole number of "
                        f"sampling periods ({sample:g} s)"
                    )
        return self

    @pydantic.model_validator(mode="after")
    def _dispersed_keys(self) -> Scenario:
        errors = []
        for key in self.dispersions:
            msg = self._dispersion_key_error(key)
            if msg:
                errors.append(f"dispersions.{key}: {msg}")
        if errors:
            raise ValueError("; ".join(errors))
        return self

    def _dispersion_key_error(self, key: str) -> str | None:
        if any(key == k or key.startswith(k + ".") for k in _STRUCTURAL_KEYS):
            return "cannot be dispersed (it selects code, not a number)"
        node: Any = self.model_dump(mode="python")
        try:
            node["controller"].update(self.controller_settings().model_dump(mode="python"))
        except (KeyError, pydantic.ValidationError):
            pass  # reported by _controller_settings
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return "no such key in the scenario"
            node = node[part]
        if isinstance(node, bool) or not isinstance(node, int | float):
            return f"not a number (a {type(node).__name__}): only numeric keys can be dispersed"
        return None

    @pydantic.model_validator(mode="after")
    def _model_and_controller_agree(self) -> Scenario:
        from coulomb_formation.control import get_controller

        n = self.n_craft
        if self.craft and self.formation.model != "cartesian":
            raise ValueError("craft: [[craft]] tables need formation.model = 'cartesian'")
        entry = get_controller(self.controller.name)
        if entry.output == "charges":
            charges = self.controller_settings().model_dump().get("charges_C")
            if charges is not None and len(charges) != n:
                raise ValueError(
                    f"controller.charges_C: {n} craft need {n} charges, got {len(charges)}"
                )
        elif n != 3:
            raise ValueError(
                f"controller.name: {self.controller.name!r} acts on the reduced state of three "
                f"craft, the scenario has {n}"
            )
        if self.disturbance.kind != "none" and n != 3:
            raise ValueError("disturbance.kind: acts on the two lengths of three craft")
        return self

    def controller_settings(self) -> BaseModel:
        """The controller's settings, validated by its registered model (defaults filled in)."""
        from coulomb_formation.control import get_controller

        entry = get_controller(self.controller.name)
        return entry.settings_model.model_validate(self.controller.settings())

    def to_toml(self) -> str:
        """The complete scenario as TOML (defaults included), valid as a scenario file."""
        data = _drop_none(self.model_dump(mode="python"))
        if not data["dispersions"]:
            del data["dispersions"]
        if not data.get("craft"):
            data.pop("craft", None)  # three craft from [initial]
        data["controller"] = {
            "name": self.controller.name,
            "sample_s": self.controller.sample_s,
            **self.controller_settings().model_dump(mode="python"),
        }
        return tomli_w.dumps(data)


def _drop_none(value: Any) -> Any:
    """TOML has no null: leave unset optional keys out."""
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


def _format_errors(exc: pydantic.ValidationError, prefix: str = "") -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        key = ".".join(p for p in (prefix, loc) if p)
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        if err["type"] == "value_error" and msg.startswith("Value error, "):
            msg = msg.removeprefix("Value error, ")
        lines.append(f"{key}: {msg}" if key else msg)
    return "; ".join(lines)


def validate_scenario(data: dict[str, Any]) -> Scenario:
    """Validate a raw scenario mapping; ScenarioError names every key at fault."""
    try:
        return Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ScenarioError(_format_errors(exc)) from None


# --- built-in scenarios -------------------------------------------------------------------------


def _builtin_dir():
    return resources.files("coulomb_formation") / "scenarios"


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions."""
    out = {}
    for entry in sorted(_builtin_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name.removesuffix(".toml")] = data.get("description", "")
    return out


def read_scenario_data(source: str | Path) -> dict[str, Any]:
    """The raw mapping of a built-in scenario name or a TOML file path."""
    path = Path(source)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {path}")
        text = path.read_text()
    else:
        name = str(source)
        entry = _builtin_dir() / f"{name}.toml"
        if not entry.is_file():
            known = ", ".join(builtin_scenarios())
            raise ScenarioError(f"unknown scenario {name!r}; built-in scenarios: {known}")
        text = entry.read_text()
        path = Path(f"{name}.toml")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from None


# --- overrides ---------------------------------------------------------------------------------


def split_key(key: str) -> list[str]:
    """The parts of a dotted key, TOML-style: ``dispersions."initial.l12"`` has two parts."""
    try:
        node: Any = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return key.split(".")
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        part, node = next(iter(node.items()))
        parts.append(part)
    return parts


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with KEY a dotted path and VALUE a TOML value (bare words are strings)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"override {text!r}: expected KEY=VALUE with a dotted KEY")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


#: Keys that say the same thing another way: overriding one drops the other.
ALTERNATIVE_KEYS = {"orbit.radius_m": "orbit.mean_motion", "orbit.mean_motion": "orbit.radius_m"}


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A copy of ``data`` with each ``KEY=VALUE`` override set at its dotted path.

    Overriding one of a pair of `ALTERNATIVE_KEYS` (orbit.radius_m / orbit.mean_motion) removes
    the other, so ``--set orbit.radius_m=...`` works on a file that gives the mean motion.
    """
    import copy

    out = copy.deepcopy(data)
    for text in overrides:
        key, value = parse_override(text)
        if key in ALTERNATIVE_KEYS:
            section, _, other = ALTERNATIVE_KEYS[key].rpartition(".")
            if isinstance(out.get(section), dict):
                out[section].pop(other, None)
        node = out
        parts = split_key(key)
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ScenarioError(
                    f"override {key}: {'.'.join(parts[: i + 1])} is a value, not a table"
                )
            node = child
        node[parts[-1]] = value
    return out


def load_scenario(source: str | Path = "paper", overrides: list[str] | None = None) -> Scenario:
    """Load a built-in scenario by name or a TOML file, apply overrides, validate."""
    data = apply_overrides(read_scenario_data(source), overrides or [])
    return validate_scenario(data)
