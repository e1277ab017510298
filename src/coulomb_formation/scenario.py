"""Scenario files: schema, loading, ``--set`` overrides and the built-in scenarios.

A scenario is a TOML document validated by the pydantic models below; unknown keys are errors.
Every validation failure is raised as `ScenarioError` (exit code 2 in the CLI), one line whose
message names the dotted key path and the rule broken (docs/errors.md): unknown keys with the
closest known key of that table, wrong types (values are strict: ``"3"`` is not a number), values
that are not physical (non-positive masses, lengths, durations; NaN or inf where not meaningful),
and settings that contradict each other (``Scenario._consistent``).

    >>> from coulomb_formation.scenario import load_scenario
    >>> sc = load_scenario("paper", overrides=["controller.disturbance_known=false"])
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
import tomli_w
from pydantic import BaseModel, ConfigDict, Field

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA, GEO_MEAN_MOTION, MU_EARTH
from coulomb_formation.errors import UserError, did_you_mean, unknown_name


class ScenarioError(UserError, ValueError):
    """A scenario (file, built-in name or override) that cannot be used; the message says why."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)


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
    min_step_s: PositiveFinite = Field(
        1e-6, description="a step size below this ends the run as a fault (dt_min), s"
    )


class Limits(_Section):
    """Bounds that end a run as a fault (docs/errors.md), checked at every step by an event.

    Collision: a centre distance r_ij falls to the contact distance
    d_ij = max(min_distance_m, R_i + R_j), R the sphere radii (``formation.radius_m`` where the
    formation has it, else 0). Escape: a centre distance exceeds ``max_length_m``. Singularity: the
    reduced model's |theta| reaches ``max_abs_theta_deg`` (its equations hold tan(theta), paper
    Eq. 13-14, singular at 90 deg).
    """

    max_length_m: PositiveFinite = Field(1.0e4, description="escape bound on centre distances, m")
    min_distance_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="keep-out distance between craft centres, m (at least R_i + R_j)"
    )
    max_abs_theta_deg: Annotated[float, Field(gt=0, lt=90)] = Field(
        89.0, description="|theta| bound of the reduced model, deg"
    )


#: Output samples a run may ask for (duration / output_dt); beyond it the arrays would not fit.
MAX_OUTPUT_SAMPLES = 10_000_000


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

    ``integrator = "fixed"`` (default): explicit Runge-Kutta ``method`` on a fixed time grid
    shared by all runs of a batch (no lockstep waste under vmap): steps of ``start_dt_s`` (None:
    1 s) for the first ``start_s`` (the initial transient of the boundary layer), then ``dt_s``
    (None: 90 % of the method's explicit stability limit for the closed loop).
    ``"exponential"``: ETDRK4 (exponential.py) on the same kind of grid, the closed-loop Jacobian
    at the target integrated exactly, ``start_dt_s`` None: 2 s, ``dt_s`` None: 300 s (at most
    ``output_dt_s``); for laws whose Jacobian stays that at the target (the paper's: the `paper`
    scenario uses it), checked along each run (fault ``stiff`` otherwise, docs/errors.md).
    ``"adaptive"``: the scenario's ``[solver]`` (diffrax PID step control), vmapped.
    Success (campaign-report): at the end |l12 - l12_d|, |l23 - l23_d| <= length_tol_m and
    |theta - theta_d|, |psi - psi_d| <= angle_tol_rad.
    """

    integrator: Literal["fixed", "exponential", "adaptive"] = "fixed"
    method: Literal["bosh3", "tsit5", "dopri5", "ralston", "heun"] = "bosh3"
    dt_s: PositiveFinite | None = None
    start_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1200.0
    start_dt_s: PositiveFinite | None = None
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

    limits: Limits = Limits()

    @property
    def n_craft(self) -> int:
        return len(self.craft) or 3

    @pydantic.model_validator(mode="after")
    def _controller_settings(self) -> Scenario:
        try:
            self.controller_settings()
        except KeyError as exc:
            raise ValueError(f"controller.name: {exc.args[0]}") from None
        except pydantic.ValidationError as exc:
            from coulomb_formation.control import get_controller

            model = get_controller(self.controller.name).settings_model
            raise ValueError(
                _format_errors(
                    exc, prefix="controller", root=model, extra_known=tuple(Controller.model_fields)
                )
            ) from None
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

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> Scenario:
        """Rules across keys: output grid, and initial/target geometry against `limits`.

        Every centre distance of the initial state (``[[craft]]`` positions on the cartesian
        model) and of the target lies strictly between the contact distance
        (`contact_distances_m`) and ``limits.max_length_m``, and on the collinear model |theta|
        is below ``limits.max_abs_theta_deg``: a run that starts (or aims) at a fault is an
        input error.
        """
        problems = []
        duration_s = self.duration_h * 3600.0
        if self.output_dt_s > duration_s:
            problems.append(
                f"output_dt_s: {self.output_dt_s:g} s is longer than the duration "
                f"({duration_s:g} s = duration_h * 3600)"
            )
        elif duration_s / self.output_dt_s > MAX_OUTPUT_SAMPLES:
            problems.append(
                f"output_dt_s: {self.output_dt_s:g} s gives {duration_s / self.output_dt_s:.3g} "
                f"samples over duration_h; at most {MAX_OUTPUT_SAMPLES:.0e}"
            )
        contact = contact_distances_m(self)
        bound = self.limits.max_length_m
        theta_max = self.limits.max_abs_theta_deg
        tables: list[tuple[str, Any]] = [
            ("craft", self) if self.craft else ("initial", self.initial)
        ]
        if self.n_craft == 3:
            tables.append(("target", self.target))
        for table, state in tables:
            distances = (
                craft_pair_distances(state) if table == "craft" else pair_distances_of(state)
            )
            for pair, (keys, dist) in distances.items():
                where = " + ".join(keys if table == "craft" else (f"{table}.{k}" for k in keys))
                if dist <= contact[pair]:
                    problems.append(
                        f"{where}: craft {pair[0]} and {pair[1]} at {dist:g} m: the distance "
                        f"must exceed the contact distance {contact[pair]:g} m "
                        "(limits.min_distance_m, or the sum of the sphere radii)"
                    )
                elif dist >= bound:
                    problems.append(
                        f"{where}: craft {pair[0]} and {pair[1]} at {dist:g} m: the distance "
                        f"must be below limits.max_length_m = {bound:g} m"
                    )
            singular = self.formation.model == "collinear" and table != "craft"
            if singular and abs(math.degrees(state.theta)) >= theta_max:
                problems.append(
                    f"{table}.theta: |{state.theta:g} rad| is not below "
                    f"limits.max_abs_theta_deg = {theta_max:g} deg (tan theta singularity)"
                )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def controller_settings(self) -> BaseModel:
        """The controller's settings, validated (strictly) by its registered model.

        Defaults are filled in; KeyError for an unknown controller name, pydantic's
        ValidationError for bad settings.
        """
        from coulomb_formation.control import get_controller

        entry = get_controller(self.controller.name)
        return entry.settings_model.model_validate(self.controller.settings(), strict=True)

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


#: Craft pair (i, j) -> (the keys of a reduced state or target it follows from, the distance).
_COLLINEAR_PAIRS = {
    (1, 2): (("l12",), lambda s: s.l12),
    (1, 3): (("l12", "l23"), lambda s: s.l12 + s.l23),
    (2, 3): (("l23",), lambda s: s.l23),
}


def pair_distances_of(
    state: ReducedState | Target,
) -> dict[tuple[int, int], tuple[tuple[str, ...], float]]:
    """Centre distance of each craft pair of a collinear state and the keys it follows from, m:
    {(1, 2): (("l12",), l12), (1, 3): (("l12", "l23"), l12 + l23), (2, 3): (("l23",), l23)}."""
    return {pair: (keys, float(fn(state))) for pair, (keys, fn) in _COLLINEAR_PAIRS.items()}


def craft_pair_distances(
    scenario: Scenario,
) -> dict[tuple[int, int], tuple[tuple[str, ...], float]]:
    """Centre distances of every pair of the ``[[craft]]`` tables (cartesian model), m, and the
    keys they follow from: {(i, j): (("craft[i-1].position_m", "craft[j-1].position_m"), r)}."""
    out: dict[tuple[int, int], tuple[tuple[str, ...], float]] = {}
    for i, j in itertools.combinations(range(1, len(scenario.craft) + 1), 2):
        a, b = scenario.craft[i - 1].position_m, scenario.craft[j - 1].position_m
        keys = (f"craft[{i - 1}].position_m", f"craft[{j - 1}].position_m")
        out[(i, j)] = (keys, math.dist(a, b))
    return out


def sphere_radii_m(scenario: Scenario) -> list[float]:
    """The craft's sphere radii, m: ``[[craft]] radius_m``, else ``formation.radius_m``."""
    default = scenario.formation.radius_m
    if scenario.craft:
        return [float(c.radius_m or default) for c in scenario.craft]
    return [float(default)] * scenario.n_craft


def contact_distances_m(scenario: Scenario) -> dict[tuple[int, int], float]:
    """Contact distance of each craft pair (i, j), 1-based, m: max(limits.min_distance_m,
    R_i + R_j). Below it the two spheres overlap (or the keep-out distance is violated)."""
    radii = sphere_radii_m(scenario)
    floor = scenario.limits.min_distance_m
    return {
        (i, j): max(floor, radii[i - 1] + radii[j - 1])
        for i, j in itertools.combinations(range(1, len(radii) + 1), 2)
    }


def _union_members(annotation: Any) -> list[Any]:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return list(typing.get_args(annotation))
    return [annotation]


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _resolve_loc(root: type[BaseModel] | None, loc: tuple) -> tuple[list[str], Any]:
    """The key path a user wrote for a pydantic error location, and the model of its table.

    pydantic puts the tag of a union member into the location (``disturbance.paper.a1``,
    ``controller.c.list[float].1``); users never wrote it, so it is dropped (``disturbance.a1``,
    ``controller.c[1]``). The model returned is that of the last table on the path (None if the
    path leaves the schema).
    """
    shown: list[str] = []
    table: Any = root  # a model class, a list of union members, ("dict", value type) or None
    for part in loc:
        if isinstance(part, int):
            if shown:
                shown[-1] += f"[{part}]"
            table = None
        elif isinstance(table, list):  # a union: `part` names the member
            table = next((m for m in table if _is_model(m) and part in _tags_of(m)), None)
        elif isinstance(table, tuple):  # a table of user-named entries: `part` is the name
            shown.append(str(part))
            table = _table_of(table[1])
        elif _is_model(table) and part in table.model_fields:
            shown.append(part)
            table = _table_of(table.model_fields[part].annotation)
        else:
            shown.append(str(part))
            table = None
    return shown, table


def _table_of(annotation: Any) -> Any:
    if typing.get_origin(annotation) is dict:
        return ("dict", typing.get_args(annotation)[1])
    if typing.get_origin(annotation) is typing.Annotated:
        return _table_of(typing.get_args(annotation)[0])
    members = _union_members(annotation)
    if len(members) > 1:
        return [_table_of(m) if typing.get_origin(m) is typing.Annotated else m for m in members]
    return members[0] if _is_model(members[0]) else None


def _tags_of(model: type[BaseModel]) -> set[Any]:
    """The values of the model's one-value Literal fields (a tagged union member's tag)."""
    tags = set()
    for field in model.model_fields.values():
        if typing.get_origin(field.annotation) is typing.Literal:
            args = typing.get_args(field.annotation)
            if len(args) == 1:
                tags.add(args[0])
    return tags


def _format_errors(
    exc: pydantic.ValidationError,
    prefix: str = "",
    root: type[BaseModel] | None = None,
    extra_known: tuple[str, ...] = (),
) -> str:
    """One line naming each key at fault and the rule: ``key: rule (got VALUE)``; joined by "; ".

    ``root`` is the model validated (default `Scenario`), used to name the known keys of a table
    for an unknown key ("did you mean"), ``prefix`` the path of that model in the scenario.
    """
    root = Scenario if root is None else root
    by_key: dict[str, tuple[list[str], str]] = {}
    for err in exc.errors():
        shown, table = _resolve_loc(root, tuple(err["loc"]))
        kind, msg, ctx = err["type"], err["msg"], err.get("ctx") or {}
        got = f" (got {_short(err.get('input'))})" if err["loc"] else ""
        if kind == "extra_forbidden":
            parent = _resolve_loc(root, tuple(err["loc"])[:-1])[1]
            known = list(parent.model_fields) if _is_model(parent) else []
            extra = extra_known if len(shown) == 1 else ()
            msg = "unknown key" + did_you_mean(shown[-1], [*known, *extra])
            if known:
                msg += f" (known: {', '.join([*extra, *known])})"
            got = ""
        elif kind == "missing":
            msg, got = "missing required key", ""
        elif kind == "literal_error":
            msg = unknown_name("value", err["input"], re.findall(r"'([^']*)'", ctx["expected"]))
            got = ""
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            tag_key = str(ctx.get("discriminator", "kind")).strip("'")
            shown = [*shown, tag_key]
            expected = re.findall(r"'([^']*)'", str(ctx.get("expected_tags", "")))
            tag = str(ctx.get("tag"))
            msg = (
                unknown_name(f"{shown[0]} {tag_key}", tag, expected)
                if kind == "union_tag_invalid"
                else f"missing required key (one of: {', '.join(expected)})"
            )
            got = ""
        elif kind == "value_error":
            msg = msg.removeprefix("Value error, ")
        key = ".".join(p for p in (prefix, ".".join(shown)) if p)
        msgs, _ = by_key.setdefault(key, ([], got))
        if msg not in msgs:
            msgs.append(msg)
    # the members of a plain union (a number or a list) fail separately: one entry per key
    return "; ".join(
        f"{k}: {' or '.join(v)}{got}" if k else " or ".join(v) + got
        for k, (v, got) in by_key.items()
    )


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    """The raw mapping of a built-in scenario name or a TOML file path.

    A source that ends in ``.toml``, contains a path separator or exists is a file; anything else
    a built-in name. ScenarioError: a missing or unreadable file (not UTF-8, a folder), invalid
    TOML (with its line and column), an unknown built-in name (with the closest one).
    """
    path = Path(source)
    text_source = str(source)
    if path.suffix == ".toml" or path.exists() or "/" in text_source or "\\" in text_source:
        if not path.exists():
            raise ScenarioError(f"scenario file not found: {path}")
        if not path.is_file():
            raise ScenarioError(f"scenario file {path} is not a file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
        except OSError as exc:
            raise ScenarioError(f"{path}: cannot be read: {exc.strerror}") from None
    else:
        name = text_source
        entry = _builtin_dir() / f"{name}.toml"
        if not name or not entry.is_file():
            raise ScenarioError(unknown_name("scenario", name, builtin_scenarios()))
        text = entry.read_text()
        path = Path(f"{name}.toml")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = "" if "line" in str(exc) else f" (line {text.count(chr(10)) + 1}, the last)"
        raise ScenarioError(f"{path}: invalid TOML: {exc}{where}") from None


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
