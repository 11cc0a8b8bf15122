"""Scenario files (config/scenarios/*.yaml): schema, validation and the parsed dataclasses.

A scenario describes the microgrid the plant simulator runs: its DGs (nominal parameters,
the true plant's uncertainty, the voltage reference), the loads with their switching
times, the measurement noise and how the metrics are evaluated. The schema is documented in
docs/plant.md. Validation is strict: an unknown key, a missing required key or a bad value
raises ValueError naming the key and the file.

Loads attach to a named bus: a DG terminal (named after the DG, ``bus: dg1``) or, with a
``network`` section (lines and buses between the DGs, docs/multi_dg.md), a network bus.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lrmpc_ros.common.config_paths import scenario_path
from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.common.timegrid import cycles_per_exact_window, round_to_grid

LOAD_TYPES = ("constant_impedance", "harmonic", "constant_power")
NOISE_UNITS = ("SI", "pu")
INITIAL_STATES = ("steady_state", "zero")


# --------------------------------------------------------------------------------------
# dataclasses
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DGSpec:
    """One DG: nominal parameters (what the controllers know) and the true plant's deviation."""

    name: str
    nominal: DGParameters
    uncertainty: Uncertainty
    v_ref: tuple[float, float]
    initial_state: str = "steady_state"
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    droop: dict | None = None  # overrides of the DG's droop parameters (config/droop.yaml)

    @property
    def true_params(self) -> DGParameters:
        """Parameters of the simulated (true) filter: nominal with the uncertainty applied."""
        return self.uncertainty.apply(self.nominal)

    def limit_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds on [v_d, v_q, i_fd, i_fq] of the true state (violation flags)."""
        lo = np.array([self.limits[k][0] for k in STATE_LIMIT_KEYS])
        hi = np.array([self.limits[k][1] for k in STATE_LIMIT_KEYS])
        return lo, hi


STATE_LIMIT_KEYS = ("v_d", "v_q", "i_fd", "i_fq")


def default_limits(p: DGParameters) -> dict[str, tuple[float, float]]:
    """Default box on the true state: the state constraints X of the tube controllers
    (lrmpc_ros.control.tube_controller): |v_d|, |v_q| <= 1.5 v_peak and
    |i_fd|, |i_fq| <= 1.5 i_peak (the inverter's current rating with 50 % overload)."""
    return {
        "v_d": (-1.5 * p.v_peak, 1.5 * p.v_peak),
        "v_q": (-1.5 * p.v_peak, 1.5 * p.v_peak),
        "i_fd": (-1.5 * p.i_peak, 1.5 * p.i_peak),
        "i_fq": (-1.5 * p.i_peak, 1.5 * p.i_peak),
    }


@dataclass(frozen=True)
class LoadSpec:
    """Fields common to every load; t_off None means it stays connected."""

    name: str
    bus: str
    t_on: float
    t_off: float | None

    type = "load"


@dataclass(frozen=True)
class ConstantImpedanceSpec(LoadSpec):
    """Constant impedance sized by S [VA] and lagging PF at the bus' rated voltage.

    topology 'series' = series R-L (one current state); 'parallel' = R || L.
    """

    S: float = 0.0
    pf: float = 1.0
    topology: str = "series"

    type = "constant_impedance"


@dataclass(frozen=True)
class HarmonicSpec(LoadSpec):
    """Nonlinear load: fundamental S1 [VA] at PF pf plus odd harmonics of total current THD.

    distribution: 'inverse' (I_h ~ 1/h), 'equal', or explicit relative weights per order.
    phases: 'rectifier' (six-pulse pattern) or explicit angles [deg] per order.
    fundamental: 'current' (a current source) or 'impedance' (a series R-L at S1, pf).
    """

    S1: float = 100e3
    pf: float = 1.0
    orders: tuple[int, ...] = (5, 7)
    thd: float = 38.0
    distribution: str | tuple[float, ...] = "inverse"
    phases: str | tuple[float, ...] = "rectifier"
    fundamental: str = "current"

    type = "harmonic"


@dataclass(frozen=True)
class ConstantPowerSpec(LoadSpec):
    """Regulated converter drawing P [W], Q [var] through a first-order current lag tau [s]."""

    P: float = 0.0
    Q: float = 0.0
    tau: float = 1e-3
    v_min_pu: float = 0.5

    type = "constant_power"


@dataclass(frozen=True)
class NoiseSpec:
    variance: float = 0.01
    unit: str = "SI"


@dataclass(frozen=True)
class MetricsSpec:
    thd_window: tuple[float, float] | str = "auto"
    thd_max_order: int = 50
    settle_time: float = 0.03


IMPEDANCE_SIDES = ("hv", "lv")


@dataclass(frozen=True)
class BusSpec:
    """A network bus (not a DG terminal). Its voltage is the state of a shunt capacitor of
    ``shunt_Q`` var (capacitive) at rated voltage; ``shunt_P`` W adds a parallel conductance."""

    name: str
    shunt_Q: float = 10e3
    shunt_P: float = 0.0


@dataclass(frozen=True)
class LineSpec:
    """A series R-L line from ``from_bus`` to ``to_bus`` (the current's positive direction).

    R [ohm], X [ohm at f_0] on the ``side`` of the 600/13 800 V transformer ('hv': referred to
    the 600 V side by (V_lv/V_hv)^2; 'lv': as given)."""

    name: str
    from_bus: str
    to_bus: str
    R: float
    X: float
    side: str = "hv"


@dataclass(frozen=True)
class PLLSpec:
    """SRF-PLL of each network bus (load-bus frequency; reference angle of harmonic loads)."""

    bandwidth_hz: float = 10.0
    zeta: float = 0.7071


@dataclass(frozen=True)
class TransformerSpec:
    """Leakage impedance of each DG's 600/13 800 V transformer, per unit on the DG's
    S_base and V_base (ideal otherwise). Folded in series into the DG's line."""

    R_pu: float = 0.0
    X_pu: float = 0.0


@dataclass(frozen=True)
class NetworkSpec:
    buses: dict[str, BusSpec]
    lines: tuple[LineSpec, ...]
    pll: PLLSpec = field(default_factory=PLLSpec)
    transformer: TransformerSpec = field(default_factory=TransformerSpec)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration: float
    dgs: dict[str, DGSpec]
    loads: tuple[LoadSpec, ...]
    measurement_noise: NoiseSpec = field(default_factory=NoiseSpec)
    metrics: MetricsSpec = field(default_factory=MetricsSpec)
    substeps: int = 10
    source: str = "<dict>"
    network: NetworkSpec | None = None  # lines and buses between the DGs (multi-DG)

    @property
    def bus_names(self) -> tuple[str, ...]:
        """Network buses (not DG terminals); empty without a network section."""
        return tuple(self.network.buses) if self.network is not None else ()

    @property
    def dg_names(self) -> tuple[str, ...]:
        return tuple(self.dgs)

    @property
    def T_s(self) -> float:
        return next(iter(self.dgs.values())).nominal.T_s

    @property
    def f_0(self) -> float:
        return next(iter(self.dgs.values())).nominal.f_0

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.T_s))

    @property
    def h_fine(self) -> float:
        """Fine (recording) step T_s / substeps [s]."""
        return self.T_s / self.substeps

    @property
    def thd_max_order(self) -> int:
        return self.metrics.thd_max_order

    def event_times(self) -> list[float]:
        """Switching instants (t_on, t_off) of all loads, rounded to the fine grid, sorted."""
        ts = []
        for ld in self.loads:
            ts.append(round_to_grid(ld.t_on, self.h_fine))
            if ld.t_off is not None:
                ts.append(round_to_grid(ld.t_off, self.h_fine))
        return sorted(ts)

    @property
    def thd_window(self) -> tuple[float, float]:
        """The THD window [t0, t1) in seconds, resolving 'auto'.

        'auto' ends at the scenario's end and starts at least ``settle_time`` after the last
        switching event, spanning the largest whole number of fundamental cycles whose
        sample count on the fine grid is an integer (at 60 Hz and 40 kHz: multiples of
        3 cycles). ValueError if no such window fits.
        """
        w = self.metrics.thd_window
        if w != "auto":
            return (float(w[0]), float(w[1]))
        h = self.h_fine
        n_total = self.n_steps * self.substeps
        t_end = n_total * h
        t_last = max([0.0] + self.event_times())
        m0 = cycles_per_exact_window(self.f_0, 1.0 / h)
        n_per_m0 = int(round(m0 / self.f_0 / h))
        available = t_end - (t_last + self.metrics.settle_time)
        blocks = int(math.floor(available / (m0 / self.f_0) + 1e-9))
        if blocks < 1:
            raise ValueError(
                f"{self.source}: metrics.thd_window 'auto': no whole-cycle window of "
                f"{m0} cycle(s) fits between the last event ({t_last} s) + settle_time "
                f"({self.metrics.settle_time} s) and the end ({t_end} s)"
            )
        n = blocks * n_per_m0
        return ((n_total - n) * h, t_end)


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------
class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def err(self, key: str, msg: str) -> ValueError:
        return ValueError(f"{self.source}: {key}: {msg}")

    def mapping(self, value: Any, key: str) -> dict:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.err(key, f"must be a mapping, got {type(value).__name__}")
        return value

    def check_keys(self, d: dict, key: str, allowed: set[str], required: set[str] = frozenset()):
        unknown = sorted(str(k) for k in set(d) - allowed)
        if unknown:
            where = f"{key}." if key else ""
            raise self.err(
                f"{where}{unknown[0]}", f"unknown key(s) {unknown}; allowed: {sorted(allowed)}"
            )
        for r in sorted(required):
            if r not in d:
                raise self.err(f"{key}.{r}" if key else r, "required key missing")

    def number(self, value: Any, key: str, *, positive=False, nonneg=False, lo=None, hi=None):
        if isinstance(value, bool):
            raise self.err(key, f"must be a number, got {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise self.err(key, f"must be a number, got {value!r}") from None
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {value!r}")
        if positive and v <= 0:
            raise self.err(key, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.err(key, f"must be >= 0, got {v!r}")
        if lo is not None and v < lo:
            raise self.err(key, f"must be >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise self.err(key, f"must be <= {hi}, got {v!r}")
        return v

    def choice(self, value: Any, key: str, choices):
        if value not in choices:
            raise self.err(key, f"must be one of {list(choices)}, got {value!r}")
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.err(key, f"must be a non-empty string, got {value!r}")
        return value


# --- loads: the fields every load has, then one parser per type --------------------------
_COMMON_LOAD_KEYS = {"name", "type", "bus", "t_on", "t_off"}
_TYPE_KEYS = {
    "constant_impedance": {"S", "pf", "topology"},
    "harmonic": {"S1", "pf", "orders", "thd", "distribution", "phases", "fundamental"},
    "constant_power": {"P", "Q", "S", "pf", "tau", "v_min_pu"},
}


def _parse_load(ctx: _Ctx, raw: Any, i: int, dg_names, duration: float, bus_names=()) -> LoadSpec:
    key = f"loads[{i}]"
    d = ctx.mapping(raw, key)
    if "type" not in d:
        raise ctx.err(f"{key}.type", f"required key missing; one of {list(LOAD_TYPES)}")
    typ = ctx.choice(d["type"], f"{key}.type", LOAD_TYPES)
    ctx.check_keys(d, key, _COMMON_LOAD_KEYS | _TYPE_KEYS[typ], {"name", "bus", "t_on"})
    name = ctx.string(d["name"], f"{key}.name")
    bus = _load_bus(ctx, d, key, dg_names, bus_names)
    t_on = ctx.number(d["t_on"], f"{key}.t_on", nonneg=True)
    if t_on >= duration:
        raise ctx.err(f"{key}.t_on", f"must be < duration ({duration}), got {t_on}")
    t_off = d.get("t_off")
    if t_off is not None:
        t_off = ctx.number(t_off, f"{key}.t_off")
        if t_off <= t_on:
            raise ctx.err(f"{key}.t_off", f"must be > t_on ({t_on}), got {t_off}")
    common = dict(name=name, bus=bus, t_on=t_on, t_off=t_off)
    return _LOAD_PARSERS[typ](ctx, d, key, common)


def _load_bus(ctx: _Ctx, d: dict, key: str, dg_names, bus_names) -> str:
    bus = ctx.string(d["bus"], f"{key}.bus")
    if bus in dg_names or bus in bus_names:
        return bus
    if bus_names:
        msg = f"unknown bus {bus!r}; buses are {list(dg_names) + list(bus_names)}"
    else:
        msg = (
            f"unknown bus {bus!r}; buses are the DG terminals {list(dg_names)} "
            "(other buses need a 'network' section)"
        )
    raise ctx.err(f"{key}.bus", msg)


def _power_factor(ctx: _Ctx, d: dict, key: str) -> float:
    return ctx.number(d.get("pf", 1.0), f"{key}.pf", positive=True, hi=1.0)


def _parse_constant_impedance(ctx: _Ctx, d: dict, key: str, common: dict) -> LoadSpec:
    if "S" not in d:
        raise ctx.err(f"{key}.S", "required key missing")
    topo = ctx.choice(d.get("topology", "series"), f"{key}.topology", ("series", "parallel"))
    S = ctx.number(d["S"], f"{key}.S", positive=True)
    return ConstantImpedanceSpec(**common, S=S, pf=_power_factor(ctx, d, key), topology=topo)


def _harmonic_orders(ctx: _Ctx, d: dict, key: str) -> list[int]:
    """The orders as written (validated); the spec holds them sorted."""
    orders = d.get("orders", [5, 7])
    if not isinstance(orders, (list, tuple)) or not orders:
        raise ctx.err(f"{key}.orders", f"must be a non-empty list, got {orders!r}")
    for j, h in enumerate(orders):
        if isinstance(h, bool) or not isinstance(h, int):
            raise ctx.err(f"{key}.orders[{j}]", f"must be an integer, got {h!r}")
        if h < 5 or h % 2 == 0 or h % 3 == 0:
            raise ctx.err(
                f"{key}.orders[{j}]",
                f"must be an odd, non-triplen order >= 5 (5, 7, 11, 13, ...), got {h}; "
                "triplen harmonics are zero sequence and cannot flow in a three-wire system",
            )
    if len(set(orders)) != len(orders):
        raise ctx.err(f"{key}.orders", f"repeated order in {list(orders)}")
    return list(orders)


def _per_order(ctx: _Ctx, d: dict, key: str, field: str, names: tuple, what: str, orders, **check):
    """A harmonic setting given by name (one of ``names``, the first is the default) or as
    one value (``what``) per order, written in the order of ``orders`` and returned aligned
    with the sorted orders."""
    v = d.get(field, names[0])
    k = f"{key}.{field}"
    if isinstance(v, str):
        return ctx.choice(v, k, names)
    if not isinstance(v, (list, tuple)):
        allowed = ", ".join(repr(n) for n in names)
        raise ctx.err(k, f"must be {allowed} or a list, got {v!r}")
    if len(v) != len(orders):
        raise ctx.err(k, f"needs one {what} per order {sorted(orders)}")
    values = [ctx.number(x, f"{k}[{j}]", **check) for j, x in enumerate(v)]
    return tuple(values[j] for j in sorted(range(len(orders)), key=lambda j: orders[j]))


def _parse_harmonic(ctx: _Ctx, d: dict, key: str, common: dict) -> LoadSpec:
    orders = _harmonic_orders(ctx, d, key)
    dist = _per_order(
        ctx, d, key, "distribution", ("inverse", "equal"), "weight", orders, positive=True
    )
    phases = _per_order(ctx, d, key, "phases", ("rectifier", "zero"), "angle [deg]", orders)
    fund = ctx.choice(
        d.get("fundamental", "current"), f"{key}.fundamental", ("current", "impedance")
    )
    return HarmonicSpec(
        **common,
        S1=ctx.number(d.get("S1", 100e3), f"{key}.S1", positive=True),
        pf=_power_factor(ctx, d, key),
        orders=tuple(sorted(orders)),
        thd=ctx.number(d.get("thd", 38.0), f"{key}.thd", positive=True),
        distribution=dist,
        phases=phases,
        fundamental=fund,
    )


def _parse_constant_power(ctx: _Ctx, d: dict, key: str, common: dict) -> LoadSpec:
    has_pq = "P" in d or "Q" in d
    has_spf = "S" in d or "pf" in d
    if has_pq and has_spf:
        raise ctx.err(
            f"{key}.S" if "S" in d else f"{key}.pf", "give either P (and Q) or S and pf, not both"
        )
    if has_spf:
        if "S" not in d:
            raise ctx.err(f"{key}.S", "required with pf")
        S = ctx.number(d["S"], f"{key}.S", positive=True)
        pf = _power_factor(ctx, d, key)
        P, Q = S * pf, S * math.sqrt(max(0.0, 1.0 - pf * pf))
    else:
        if "P" not in d:
            raise ctx.err(f"{key}.P", "required key missing (or give S and pf)")
        P = ctx.number(d["P"], f"{key}.P", positive=True)
        Q = ctx.number(d.get("Q", 0.0), f"{key}.Q")
    return ConstantPowerSpec(
        **common,
        P=P,
        Q=Q,
        tau=ctx.number(d.get("tau", 1e-3), f"{key}.tau", positive=True),
        v_min_pu=ctx.number(d.get("v_min_pu", 0.5), f"{key}.v_min_pu", positive=True, hi=1.0),
    )


_LOAD_PARSERS = {
    "constant_impedance": _parse_constant_impedance,
    "harmonic": _parse_harmonic,
    "constant_power": _parse_constant_power,
}


# --- DGs ---------------------------------------------------------------------------------
def _parse_dg(ctx: _Ctx, name: str, raw: Any) -> DGSpec:
    key = f"dgs.{name}"
    d = ctx.mapping(raw, key)
    ctx.check_keys(
        d, key, {"parameters", "uncertainty", "reference", "initial_state", "limits", "droop"}
    )
    params_raw = ctx.mapping(d.get("parameters"), f"{key}.parameters")
    known = set(DGParameters.__dataclass_fields__)
    ctx.check_keys(params_raw, f"{key}.parameters", known)
    for k, v in params_raw.items():
        ctx.number(v, f"{key}.parameters.{k}", positive=True)
    try:
        nominal = DGParameters.from_dict({k: float(v) for k, v in params_raw.items()})
    except ValueError as e:
        raise ctx.err(f"{key}.parameters", str(e)) from None
    unc = _parse_uncertainty(ctx, d.get("uncertainty", "default"), f"{key}.uncertainty")
    ref = ctx.mapping(d.get("reference"), f"{key}.reference")
    ctx.check_keys(ref, f"{key}.reference", {"v_d", "v_q"})
    v_d = ctx.number(ref.get("v_d", nominal.v_peak), f"{key}.reference.v_d")
    v_q = ctx.number(ref.get("v_q", 0.0), f"{key}.reference.v_q")
    init = ctx.choice(
        d.get("initial_state", "steady_state"), f"{key}.initial_state", INITIAL_STATES
    )
    droop = None
    if "droop" in d:
        # the droop layer's settings, kept as given: the plant does not interpret them, the
        # orchestrator checks them against the droop core (names and values) before a run
        dr = ctx.mapping(d["droop"], f"{key}.droop")
        for k, v in dr.items():
            if not isinstance(v, str):
                ctx.number(v, f"{key}.droop.{k}")
        droop = dict(dr)
    return DGSpec(
        name=name,
        nominal=nominal,
        uncertainty=unc,
        v_ref=(v_d, v_q),
        initial_state=init,
        limits=_parse_limits(ctx, d.get("limits"), f"{key}.limits", nominal),
        droop=droop,
    )


def _parse_uncertainty(ctx: _Ctx, raw: Any, key: str) -> Uncertainty:
    """'default' (the paper's upper bound), 'none' / null, or relative deviations."""
    if raw == "default":
        return Uncertainty()
    if raw is None or raw == "none":
        return Uncertainty(0.0, 0.0, 0.0)
    u = ctx.mapping(raw, key)
    ctx.check_keys(u, key, set(Uncertainty.__dataclass_fields__))
    vals = {k: ctx.number(v, f"{key}.{k}", lo=-0.999999, hi=0.999999) for k, v in u.items()}
    return Uncertainty(**{**Uncertainty().__dict__, **vals})


def _parse_limits(ctx: _Ctx, raw: Any, key: str, nominal: DGParameters) -> dict:
    """Bounds on the true state: default_limits, overridden per key by [lower, upper]."""
    lim_raw = ctx.mapping(raw, key)
    ctx.check_keys(lim_raw, key, set(STATE_LIMIT_KEYS))
    limits = default_limits(nominal)
    for k, v in lim_raw.items():
        kk = f"{key}.{k}"
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ctx.err(kk, f"must be [lower, upper] in SI units, got {v!r}")
        lo, hi = ctx.number(v[0], f"{kk}[0]"), ctx.number(v[1], f"{kk}[1]")
        if not lo < hi:
            raise ctx.err(kk, f"needs lower < upper, got {v!r}")
        limits[k] = (lo, hi)
    return limits


def _parse_dgs(ctx: _Ctx, raw: Any) -> dict[str, DGSpec]:
    dgs_raw = ctx.mapping(raw, "dgs")
    if not dgs_raw:
        raise ctx.err("dgs", "at least one DG is required")
    dgs = {}
    for dg_name, dg_raw in dgs_raw.items():
        if not isinstance(dg_name, str) or not dg_name:
            raise ctx.err(f"dgs.{dg_name}", "DG names must be non-empty strings (dg1, dg2, ...)")
        dgs[dg_name] = _parse_dg(ctx, dg_name, dg_raw)
    _check_shared(ctx, dgs, ("T_s", "f_0"), "must be the same for all DGs")
    return dgs


def _check_shared(ctx: _Ctx, dgs: dict[str, DGSpec], names, msg: str) -> None:
    first = next(iter(dgs.values())).nominal
    for dg in dgs.values():
        for k in names:
            if getattr(dg.nominal, k) != getattr(first, k):
                raise ctx.err(f"dgs.{dg.name}.parameters.{k}", msg)


# --- the network -------------------------------------------------------------------------
def _parse_network(ctx: _Ctx, raw: Any, dgs: dict[str, DGSpec]) -> NetworkSpec:
    d = ctx.mapping(raw, "network")
    ctx.check_keys(d, "network", {"buses", "lines", "pll", "transformer"})
    _check_shared(
        ctx, dgs, ("V_base", "transformer_ratio"), "must be the same for all DGs of a network"
    )
    buses = _parse_buses(ctx, d.get("buses"), dgs)
    lines = _parse_lines(ctx, d.get("lines"), set(dgs) | set(buses))
    connected = {ln.from_bus for ln in lines} | {ln.to_bus for ln in lines}
    for b in buses:
        if b not in connected:
            raise ctx.err(f"network.buses.{b}", "bus is not connected to any line")
    pll_raw = ctx.mapping(d.get("pll"), "network.pll")
    ctx.check_keys(pll_raw, "network.pll", {"bandwidth_hz", "zeta"})
    pll = PLLSpec(
        bandwidth_hz=ctx.number(
            pll_raw.get("bandwidth_hz", 10.0), "network.pll.bandwidth_hz", positive=True
        ),
        zeta=ctx.number(pll_raw.get("zeta", 0.7071), "network.pll.zeta", positive=True),
    )
    tr = _parse_transformer(ctx, d.get("transformer"), dgs, lines)
    modes = {dg.initial_state for dg in dgs.values()}
    if len(modes) > 1:
        raise ctx.err("dgs", "all DGs of a network need the same initial_state")
    return NetworkSpec(buses=buses, lines=tuple(lines), pll=pll, transformer=tr)


def _parse_buses(ctx: _Ctx, raw: Any, dgs) -> dict[str, BusSpec]:
    buses: dict[str, BusSpec] = {}
    for name, b in ctx.mapping(raw, "network.buses").items():
        key = f"network.buses.{name}"
        if not isinstance(name, str) or not name:
            raise ctx.err(key, "bus names must be non-empty strings")
        if name in dgs:
            raise ctx.err(key, f"{name!r} is a DG terminal; network buses need other names")
        b = ctx.mapping(b, key)
        ctx.check_keys(b, key, {"shunt_Q", "shunt_P"})
        buses[name] = BusSpec(
            name=name,
            shunt_Q=ctx.number(b.get("shunt_Q", 10e3), f"{key}.shunt_Q", positive=True),
            shunt_P=ctx.number(b.get("shunt_P", 0.0), f"{key}.shunt_P", nonneg=True),
        )
    return buses


def _parse_lines(ctx: _Ctx, raw: Any, nodes: set[str]) -> list[LineSpec]:
    lines_raw = raw or []
    if not isinstance(lines_raw, list):
        raise ctx.err("network.lines", "must be a list")
    lines: list[LineSpec] = []
    for i, ln in enumerate(lines_raw):
        key = f"network.lines[{i}]"
        ln = ctx.mapping(ln, key)
        ctx.check_keys(
            ln, key, {"name", "from", "to", "R", "X", "side"}, {"name", "from", "to", "X"}
        )
        nm = ctx.string(ln["name"], f"{key}.name")
        if nm in nodes or any(nm == other.name for other in lines):
            raise ctx.err(f"{key}.name", f"duplicate name {nm!r}")
        a, b = ctx.string(ln["from"], f"{key}.from"), ctx.string(ln["to"], f"{key}.to")
        for k, v in (("from", a), ("to", b)):
            if v not in nodes:
                raise ctx.err(f"{key}.{k}", f"unknown bus {v!r}; buses are {sorted(nodes)}")
        if a == b:
            raise ctx.err(f"{key}.to", "a line needs two different buses")
        lines.append(
            LineSpec(
                name=nm,
                from_bus=a,
                to_bus=b,
                R=ctx.number(ln.get("R", 0.0), f"{key}.R", nonneg=True),
                X=ctx.number(ln["X"], f"{key}.X", positive=True),
                side=ctx.choice(ln.get("side", "hv"), f"{key}.side", IMPEDANCE_SIDES),
            )
        )
    return lines


def _parse_transformer(ctx: _Ctx, raw: Any, dgs, lines: list[LineSpec]) -> TransformerSpec:
    if raw is None or raw == "none":
        return TransformerSpec()
    tr_raw = ctx.mapping(raw, "network.transformer")
    ctx.check_keys(tr_raw, "network.transformer", {"R_pu", "X_pu"})
    tr = TransformerSpec(
        R_pu=ctx.number(tr_raw.get("R_pu", 0.0), "network.transformer.R_pu", nonneg=True),
        X_pu=ctx.number(tr_raw.get("X_pu", 0.0), "network.transformer.X_pu", nonneg=True),
    )
    if tr.R_pu or tr.X_pu:
        for g in dgs:
            n_lines = sum(g in (ln.from_bus, ln.to_bus) for ln in lines)
            if n_lines > 1:
                raise ctx.err(
                    "network.transformer",
                    f"{g} has {n_lines} lines; the transformer impedance is folded into "
                    "the DG's line, so each DG may have one line only",
                )
    return tr


# --- the whole file ----------------------------------------------------------------------
_TOP_KEYS = {
    "name",
    "description",
    "duration",
    "dgs",
    "loads",
    "measurement_noise",
    "metrics",
    "simulation",
    "network",
}


def parse_scenario(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a scenario mapping (as read from YAML) and build the Scenario."""
    ctx = _Ctx(source)
    d = ctx.mapping(data, "<top level>")
    ctx.check_keys(d, "", _TOP_KEYS, {"name", "duration", "dgs"})
    name = ctx.string(d["name"], "name")
    description = d.get("description", "")
    if not isinstance(description, str):
        raise ctx.err("description", "must be a string")
    duration = ctx.number(d["duration"], "duration", positive=True)
    dgs = _parse_dgs(ctx, d["dgs"])
    substeps = _parse_substeps(ctx, d.get("simulation"))
    T_s = next(iter(dgs.values())).nominal.T_s
    if abs(duration / T_s - round(duration / T_s)) > 1e-6:
        raise ctx.err("duration", f"must be a whole number of T_s = {T_s} s, got {duration}")
    loads_raw = d.get("loads") or []
    if not isinstance(loads_raw, list):
        raise ctx.err("loads", "must be a list")
    network = _parse_network(ctx, d["network"], dgs) if "network" in d else None
    bus_names = tuple(network.buses) if network is not None else ()
    loads = tuple(
        _parse_load(ctx, ld, i, tuple(dgs), duration, bus_names) for i, ld in enumerate(loads_raw)
    )
    names = [ld.name for ld in loads]
    for i, n in enumerate(names):
        if n in names[:i] or n in dgs or n in bus_names:
            raise ctx.err(f"loads[{i}].name", f"duplicate name {n!r}")
    nz = ctx.mapping(d.get("measurement_noise"), "measurement_noise")
    ctx.check_keys(nz, "measurement_noise", {"variance", "unit"})
    noise = NoiseSpec(
        variance=ctx.number(nz.get("variance", 0.01), "measurement_noise.variance", nonneg=True),
        unit=ctx.choice(nz.get("unit", "SI"), "measurement_noise.unit", NOISE_UNITS),
    )
    metrics = _parse_metrics(ctx, d.get("metrics"), duration)
    sc = Scenario(
        name=name,
        description=description,
        duration=duration,
        dgs=dgs,
        loads=loads,
        measurement_noise=noise,
        metrics=metrics,
        substeps=substeps,
        source=source,
        network=network,
    )
    if metrics.thd_window != "auto":
        _check_window(ctx, sc, metrics.thd_window)
    return sc


def _parse_substeps(ctx: _Ctx, raw: Any) -> int:
    sim = ctx.mapping(raw, "simulation")
    ctx.check_keys(sim, "simulation", {"substeps"})
    substeps = sim.get("substeps", 10)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ctx.err("simulation.substeps", f"must be an integer >= 1, got {substeps!r}")
    return substeps


def _parse_metrics(ctx: _Ctx, raw: Any, duration: float) -> MetricsSpec:
    mt = ctx.mapping(raw, "metrics")
    ctx.check_keys(mt, "metrics", {"thd_window", "thd_max_order", "settle_time"})
    win = mt.get("thd_window", "auto")
    if win != "auto":
        if not isinstance(win, (list, tuple)) or len(win) != 2:
            raise ctx.err("metrics.thd_window", f"must be 'auto' or [t0, t1], got {win!r}")
        t0 = ctx.number(win[0], "metrics.thd_window[0]", nonneg=True)
        t1 = ctx.number(win[1], "metrics.thd_window[1]", positive=True)
        if not (t0 < t1 <= duration + 1e-12):
            raise ctx.err(
                "metrics.thd_window", f"needs t0 < t1 <= duration ({duration}), got {win!r}"
            )
        win = (t0, t1)
    max_order = mt.get("thd_max_order", 50)
    if isinstance(max_order, bool) or not isinstance(max_order, int) or max_order < 2:
        raise ctx.err("metrics.thd_max_order", f"must be an integer >= 2, got {max_order!r}")
    return MetricsSpec(
        thd_window=win,
        thd_max_order=max_order,
        settle_time=ctx.number(mt.get("settle_time", 0.03), "metrics.settle_time", nonneg=True),
    )


def _check_window(ctx: _Ctx, sc: Scenario, win) -> None:
    h = sc.h_fine
    for j, t in enumerate(win):
        if abs(t / h - round(t / h)) > 1e-6:
            raise ctx.err(
                f"metrics.thd_window[{j}]", f"must lie on the fine grid (multiple of {h} s)"
            )
    n = int(round((win[1] - win[0]) / h))
    cycles = n * h * sc.f_0
    if abs(cycles - round(cycles)) > 1e-6:
        m0 = cycles_per_exact_window(sc.f_0, 1.0 / h)
        raise ctx.err(
            "metrics.thd_window",
            f"{win[1] - win[0]} s is {cycles:.4f} cycles; the window must hold a whole number "
            f"of cycles with an integer sample count (a multiple of {m0} cycles here)",
        )


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """Load and validate a scenario: a name in config/scenarios/ or a path to a YAML file."""
    path = Path(scenario_path(name_or_path))
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML: {e}") from None
    return parse_scenario(data, source=str(path))
