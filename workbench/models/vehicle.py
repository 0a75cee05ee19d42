"""Vehicle description: one TOML file that names its component files (see maps/README.md)."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..shipped import MAPS_DIR
from ..units import AIR_DENSITY_KG_PER_M3, AS_PER_AH, GRAVITY_MPS2, RAD_PER_S_PER_RPM
from .components import Battery, Engine, Motor
from .schema import validate_vehicle
from .tables import cached_load

DEFAULT_VEHICLE = "hybrid_wagon_cng"
CONVENTIONAL_VEHICLE = "conventional_wagon_gasoline"


@dataclass(frozen=True, repr=False)
class Vehicle:
    """A parallel hybrid (engine - clutch1 - motor - clutch2 - gearbox) or a conventional car.

    Road load is either physical (``rolling_resistance``, ``drag_coefficient``,
    ``frontal_area_m2``) or coast-down coefficients F = f0 + f1 v + f2 v^2 (``road_load_n``).
    """

    name: str
    mass_kg: float
    wheel_radius_m: float
    wheel_inertia_kg_m2: float  # of one wheel; eq. 2.2 counts four
    gear_ratios: np.ndarray  # overall ratio i_n of each gear (gearbox x final drive)
    driveline_efficiency: np.ndarray  # per gear, eq. 2.3
    engine: Engine
    motor: Motor | None = None
    battery: Battery | None = None
    motor_ratio: float = 1.0  # motor speed / gearbox-input shaft speed
    rolling_resistance: float = 0.0
    drag_coefficient: float = 0.0
    frontal_area_m2: float = 0.0
    road_load_n: tuple | None = None  # (f0 [N], f1 [N s/m], f2 [N s^2/m^2])
    extra_inertia_kg_m2: float = 0.0  # clutches etc., on the engine shaft
    efficiency_map: object = None  # GearboxEfficiencyMap, PerGearEfficiencyMaps or None: replaces driveline_efficiency
    braking_losses: bool = True  # [driveline] braking_rule: 'losses' (the efficiency applies when braking) or 'lossless'
    recuperation_share: float = 1.0 / 3.0
    standstill_charging_speed_radps: float = 2500 * RAD_PER_S_PER_RPM
    standstill_charging: bool = True  # the engine may charge the battery at standstill (paper, ch. 4)
    engine_min_speed_radps: float | None = None  # lowest coupled engine speed; None: clutch1 slips below idle
    auxiliary_power_w: float = 0.0
    air_density_kg_per_m3: float = AIR_DENSITY_KG_PER_M3
    gravity_mps2: float = GRAVITY_MPS2
    path: Path | None = None
    sources: dict = field(default_factory=dict)
    # the conventional counterpart the saving is measured against (a shipped name or a vehicle
    # file), from the file's [reference]; None: no saving is stated
    reference: str | None = None
    # the checked vehicle-file contents it was built from (None when built in Python): design
    # variants change its keys (workbench.models.design)
    source_data: dict | None = field(default=None, compare=False, repr=False)

    def __repr__(self) -> str:
        kind = "hybrid" if self.is_hybrid else "conventional"
        extra = ""
        if self.is_hybrid:
            extra = f", battery {self.battery.capacity_as / 3600:.1f} Ah at {float(np.mean(self.battery.u_internal_v)):.0f} V"
        return f"Vehicle({self.name!r}, {kind}, {self.mass_kg:.0f} kg, {self.n_gears} gears{extra})"

    def _repr_html_(self) -> str:
        from html import escape

        rows = [("name", self.name), ("mass", f"{self.mass_kg:.0f} kg"), ("gears (overall ratios)", ", ".join(f"{r:.2f}" for r in self.gear_ratios)),
                ("engine", self.engine.name), ("motor", self.motor.name if self.motor else "none"),
                ("battery", f"{self.battery.name}, {self.battery.capacity_as / 3600:.1f} Ah" if self.battery else "none"),
                ("file", str(self.path) if self.path else "built in Python")]
        body = "".join(f"<tr><th style='text-align:left'>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in rows)
        return f"<table>{body}</table>"

    @property
    def is_hybrid(self) -> bool:
        return self.motor is not None and self.battery is not None

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)

    @property
    def engine_side_inertia_kg_m2(self) -> float:
        """J_en of eq. 2.4: 'engines + clutches', on the gearbox input shaft, clutch1 closed."""
        return self.engine.inertia_kg_m2 + self.decoupled_inertia_kg_m2

    @property
    def decoupled_inertia_kg_m2(self) -> float:
        """What stays on the gearbox input shaft with clutch1 open: the clutches and the motor
        (its inertia times the square of its ratio)."""
        j = self.extra_inertia_kg_m2
        if self.motor is not None:
            j += self.motor.inertia_kg_m2 * self.motor_ratio ** 2
        return j

    def with_battery_strings(self, factor: float) -> "Vehicle":
        """The same vehicle with ``factor`` times the battery strings in parallel (see Battery.scaled).
        Its name tells the new capacity: "..., 6 Ah NiMH" becomes "..., 12 Ah NiMH (battery x2)"."""
        if self.battery is None:
            raise InputError(self.name, "battery", "a vehicle without a battery cannot scale it")
        import numbers

        if isinstance(factor, bool) or not isinstance(factor, numbers.Real) or not 0 < float(factor) < float("inf"):
            raise InputError(self.name, "battery strings factor", f"{factor!r} is not a positive finite number")
        battery = self.battery.scaled(factor)
        if float(factor) == 1.0:
            return dataclasses.replace(self, battery=battery)
        old_ah, new_ah = f"{self.battery.capacity_as / AS_PER_AH:g} Ah", f"{battery.capacity_as / AS_PER_AH:.3g} Ah"
        name = self.name.replace(old_ah, new_ah) if old_ah in self.name else f"{self.name}, {new_ah}"
        return dataclasses.replace(self, battery=battery, name=f"{name} (battery x{float(factor):g})")

    def to_toml(self, path: str | Path | None = None, overwrite: bool = False) -> str:
        """The vehicle file of this vehicle (as loaded, or as a design variant made it), as text;
        written to ``path`` too if given (never over an existing file unless ``overwrite``).
        Component files are named so that the new file finds them: by name where they are
        shipped, else by their absolute path."""
        import json

        from .schema import FREE_SECTIONS, VEHICLE_SCHEMA

        if self.source_data is None:
            raise InputError(self.name, "to_toml", "the vehicle was built in Python, not from a vehicle file; "
                             "load a file and change it with workbench.models.design.variant")
        from .design import _same_build

        if not _same_build(self, vehicle_from_dict(copy.deepcopy(self.source_data), self.path or Path("."))):
            raise InputError(self.name, "to_toml", "the vehicle was changed in Python after it was loaded (for example "
                             "with_battery_strings or dataclasses.replace), so its file would describe another vehicle; "
                             "change it with workbench.models.design.variant instead")
        data = copy.deepcopy(self.source_data)
        where = self.path or Path(".")
        for section, keys in VEHICLE_SCHEMA.items():
            for key, spec in keys.items():
                if section and spec.kind in ("file", "files") and key in data.get(section, {}):
                    names = data[section][key] if spec.kind == "files" else [data[section][key]]
                    kept = []
                    for name in names:
                        found = _component_file(where, section, key, {section: {key: name}})
                        kept.append(found.name if found.parent == MAPS_DIR.resolve() else str(found))
                    data[section][key] = kept if spec.kind == "files" else kept[0]
        if self.reference is not None:
            data["reference"] = {"vehicle": self.reference}

        def value(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, (int, float)):
                return repr(v) if isinstance(v, int) else repr(float(v))
            if isinstance(v, list):
                return "[" + ", ".join(value(x) for x in v) + "]"
            return json.dumps(str(v), ensure_ascii=False)

        lines = [f"# {self.name}: written by workbench (Vehicle.to_toml)", f"name = {value(data.get('name', self.name))}"]
        for section in [s for s in VEHICLE_SCHEMA if s] + sorted(FREE_SECTIONS):
            if section in data:
                lines += ["", f"[{section}]"] + [f"{k} = {value(v)}" for k, v in data[section].items()]
        text = "\n".join(lines) + "\n"
        if path is not None:
            from ..files import write_text_atomically

            target = Path(path)
            if target.exists() and not overwrite:
                raise InputError(target, "to_toml", "exists; give another file name (or overwrite=True)")
            write_text_atomically(target, text)
        return text

    @staticmethod
    def names() -> list[str]:
        """The shipped vehicles."""
        return sorted(p.stem for p in MAPS_DIR.glob("*.toml"))

    @classmethod
    def load(cls, name_or_path: str | Path = DEFAULT_VEHICLE) -> "Vehicle":
        if not isinstance(name_or_path, (str, Path)) or not str(name_or_path).strip():
            raise InputError(repr(name_or_path), "vehicle", "is neither a vehicle name nor a vehicle file")
        path = Path(name_or_path)
        if path.exists() and not path.is_file():
            raise InputError(path, "vehicle", "is a folder or a device, not a vehicle file")
        if not path.suffix and not path.is_file():  # a name; a file without a suffix is still a file
            path = MAPS_DIR / f"{name_or_path}.toml"
            if not path.exists():
                raise InputError(name_or_path, "vehicle name", f"no such vehicle; shipped vehicles are {cls.names()}")
        if not path.is_file():
            raise InputError(path, "file", "does not exist")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as e:
            raise InputError(path, "TOML", str(e)) from None
        except UnicodeDecodeError as e:
            raise InputError(path, f"byte {e.start}", "is not UTF-8 text: a TOML vehicle file is expected") from None
        return vehicle_from_dict(data, path)


@dataclass(frozen=True)
class GearboxEfficiencyMap:
    """Driveline efficiency over gearbox-input speed and input torque (a grid file, ``# values:
    efficiency``). A torque axis of magnitudes (all >= 0) serves both directions of the power
    flow; an axis with negative torques is a signed map (negative: power flowing back from the
    wheels, braking). Bilinear, clamped at the edges."""

    speed_radps: np.ndarray
    torque_nm: np.ndarray
    efficiency: np.ndarray
    path: Path | None = None
    extrapolation: str = "clamp"  # [driveline] map_extrapolation: beyond the map's edges (error, clamp, linear)

    @property
    def signed(self) -> bool:
        return bool(self.torque_nm[0] < 0)

    @classmethod
    def from_file(cls, path: Path, extrapolation: str = "clamp") -> "GearboxEfficiencyMap":
        from .tables import read_grid

        g = read_grid(path, "speed_rpm", "torque_nm")
        if g.metadata.get("values") != "efficiency":
            raise InputError(path, "metadata 'values'", f"{g.metadata.get('values')!r}: a gearbox map gives '# values: efficiency'"
                             if "values" in g.metadata else "missing: a gearbox map needs the line '# values: efficiency'")
        if np.any((g.values <= 0) | (g.values > 1)):
            i, j = np.argwhere((g.values <= 0) | (g.values > 1))[0]
            raise InputError(path, f"speed {g.row_values[i]:g} rpm, torque {g.column_values[j]:g} N m",
                             f"efficiency {g.values[i, j]:g} is not in (0, 1]")
        return cls(g.row_values * RAD_PER_S_PER_RPM, g.column_values, g.values, path, extrapolation)

    def __call__(self, speed_radps, torque_nm):
        from .components import bilinear

        t = np.asarray(torque_nm, float)
        return bilinear(self.speed_radps, self.torque_nm, self.efficiency, speed_radps, t if self.signed else np.abs(t),
                        self.extrapolation)

    def check(self, speed_radps, torque_nm, relevant, where) -> None:
        """Raise where a relevant point (a moving step in a gear the power train can turn) lies
        beyond the map under the rule ``error``, or where ``linear`` extrapolation leaves (0, 1].
        ``where(k)`` names point k (its step and gear)."""
        w = np.asarray(speed_radps, float)
        t = np.asarray(torque_nm, float)
        t = t if self.signed else np.abs(t)
        tol = 1e-9
        if self.extrapolation == "error":
            out = relevant & ((w < self.speed_radps[0] - tol) | (w > self.speed_radps[-1] * (1 + tol))
                              | (t < self.torque_nm[0] - tol) | (t > self.torque_nm[-1] * (1 + tol) + tol))
            if out.any():
                k = np.argwhere(out)[0]
                raise InputError(self.path, where(k), f"{w[tuple(k)] / RAD_PER_S_PER_RPM:.0f} rpm, {t[tuple(k)]:.1f} N m is "
                                 f"beyond the map ({self.speed_radps[0] / RAD_PER_S_PER_RPM:g} to "
                                 f"{self.speed_radps[-1] / RAD_PER_S_PER_RPM:g} rpm, {self.torque_nm[0]:g} to "
                                 f"{self.torque_nm[-1]:g} N m); {int(out.sum())} such points: extend the map, or set "
                                 "[driveline] map_extrapolation = 'clamp' or 'linear'")
        elif self.extrapolation == "linear":
            eta = self(w, np.asarray(torque_nm, float))
            bad = relevant & ((eta <= 0) | (eta > 1))
            if bad.any():
                k = np.argwhere(bad)[0]
                raise InputError(self.path, where(k), f"linear extrapolation gives the efficiency {eta[tuple(k)]:.4g} at "
                                 f"{w[tuple(k)] / RAD_PER_S_PER_RPM:.0f} rpm, {t[tuple(k)]:.1f} N m (not in (0, 1]): "
                                 "extend the map or use [driveline] map_extrapolation = 'clamp'")


@dataclass(frozen=True)
class PerGearEfficiencyMaps:
    """One :class:`GearboxEfficiencyMap` per gear (``[driveline] efficiency_maps``): called with
    (steps, gears) arrays, each gear's column is read from its own map."""

    maps: tuple

    def __call__(self, speed_radps, torque_nm):
        w, t = np.broadcast_arrays(np.asarray(speed_radps, float), np.asarray(torque_nm, float))
        return np.stack([m(w[..., g], t[..., g]) for g, m in enumerate(self.maps)], axis=-1)

    def check(self, speed_radps, torque_nm, relevant, where) -> None:
        w, t, r = np.broadcast_arrays(np.asarray(speed_radps, float), np.asarray(torque_nm, float), relevant)
        for g, m in enumerate(self.maps):
            m.check(w[..., g], t[..., g], r[..., g], lambda k, g=g: where((*k, g)))


def _get(data: dict, path: Path, section: str, key: str, default=None, kind=float):
    table = data.get(section, {})
    if key not in table:
        if default is not None:
            return default
        raise InputError(path, f"[{section}] {key}", "missing")
    value = table[key]
    try:
        if kind is float:
            v = float(value)
            if not np.isfinite(v):
                raise ValueError
            return v
        return kind(value)
    except (TypeError, ValueError):
        raise InputError(path, f"[{section}] {key}", f"{value!r} is not a valid {kind.__name__}") from None


def _component_file(path: Path, section: str, key: str, data: dict) -> Path:
    name = data.get(section, {}).get(key)
    if name is None:
        raise InputError(path, f"[{section}] {key}", "missing: name the component file")
    for base in (path.parent, MAPS_DIR):
        try:
            candidate = (base / name).resolve()
            found = candidate.is_file()
        except (OSError, ValueError):  # a name the file system cannot take
            found = False
        if found:
            return candidate
    raise InputError(path, f"[{section}] {key}",
                     f"names '{name}', which does not exist (looked beside the vehicle file and in {MAPS_DIR})")


def vehicle_from_dict(data: dict, path: Path) -> Vehicle:
    validate_vehicle(data, path)  # every key known, typed, finite and in range (models/schema.py)
    body = data.get("body", {})
    positive = lambda section, key, default=None: _positive(data, path, section, key, default)  # noqa: E731
    ratios = np.asarray(data.get("driveline", {}).get("gear_ratios", []), float)
    final = positive("driveline", "final_drive_ratio", 1.0)
    if ratios.size == 0 or np.any(ratios <= 0):
        raise InputError(path, "[driveline] gear_ratios", "needs a list of positive gearbox ratios")
    eff = data.get("driveline", {}).get("efficiency", None)
    eff_map = None
    gearbox_rule = data.get("driveline", {}).get("map_extrapolation", "clamp")
    if "efficiency_map" in data.get("driveline", {}):
        eff_map = GearboxEfficiencyMap.from_file(_component_file(path, "driveline", "efficiency_map", data), gearbox_rule)
        eff = 1.0 if eff is None else eff
    if "efficiency_maps" in data.get("driveline", {}):  # one per gear
        names = data["driveline"]["efficiency_maps"]
        maps = []
        for k, name in enumerate(names):
            one = {"driveline": {"efficiency_map": name}}
            maps.append(GearboxEfficiencyMap.from_file(_component_file(path, "driveline", "efficiency_map", one), gearbox_rule))
        eff_map = PerGearEfficiencyMaps(tuple(maps))
        eff = 1.0 if eff is None else eff
    if eff is None:
        raise InputError(path, "[driveline] efficiency", "missing (a number, one per gear, or efficiency_map)")
    if np.ndim(eff) == 1 and len(eff) == 1:  # [0.92]: one number for every gear
        eff = eff[0]
    eff = np.broadcast_to(np.asarray(eff, float), ratios.shape).copy() if np.ndim(eff) == 0 or len(eff) == len(ratios) else None
    if eff is None or np.any((eff <= 0) | (eff > 1)):
        raise InputError(path, "[driveline] efficiency", "must be one number or one per gear, each in (0, 1]")
    fuel_factor = data["engine"].get("co2_g_per_g_fuel")
    engine = cached_load(Engine.from_files, _component_file(path, "engine", "map", data),
                         _component_file(path, "engine", "full_load", data),
                         **({} if fuel_factor is None else {"co2_g_per_g_fuel": float(fuel_factor)}),
                         extrapolation=data["engine"].get("map_extrapolation", "error"))
    engine = engine.scaled(data["engine"].get("displacement_scale", 1.0))  # the map's engine at another size
    if data["engine"].get("fuel_cut_off", "zero_torque") == "drag_torque":
        if not np.any(engine.drag_torque_nm > 0):
            raise InputError(path, "[engine] fuel_cut_off", f"'drag_torque', but {data['engine']['full_load']} gives no "
                             "drag torque (a drag_torque_nm column with positive values)")
        engine = dataclasses.replace(engine, fuel_cut_off="drag_torque")
    motor = battery = None
    if "motor" in data:
        motor = cached_load(Motor.from_files, _component_file(path, "motor", "map", data),
                            _component_file(path, "motor", "limits", data),
                            extrapolation=data["motor"].get("map_extrapolation", "error"),
                            no_load_losses=data["motor"].get("no_load_losses", "nearest"))
        motor = motor.scaled(data["motor"].get("power_scale", 1.0)).with_inverter(data["motor"].get("inverter_efficiency", 1.0))
    if "battery" in data:
        b = data["battery"]
        strings = int(b.get("strings_in_parallel", 1))
        limits = {}
        for key in ("max_discharge_current_a", "max_charge_current_a", "max_discharge_power_w", "max_charge_power_w"):
            if key in b:
                # current limits are those of one string (a pack of n strings takes n times the
                # current); power limits are the whole pack's (or its inverter's)
                limits[key] = positive("battery", key) * (strings if key.endswith("current_a") else 1)
        battery = cached_load(Battery.from_file, _component_file(path, "battery", "file", data),
                                    modules_in_series=int(b.get("modules_in_series", 1)),
                                    strings_in_parallel=strings,
                                    extrapolation=b.get("table_extrapolation", "error"), **limits)
        if "coulombic_efficiency" in b:
            ce = _get(data, path, "battery", "coulombic_efficiency")
            if not 0 < ce <= 1:
                raise InputError(path, "[battery] coulombic_efficiency", f"{ce} is not in (0, 1]")
            battery = dataclasses.replace(battery, coulombic_efficiency=ce)
    if (motor is None) != (battery is None):
        raise InputError(path, "[motor]/[battery]", "a hybrid needs both a motor and a battery")
    road_load = None
    if "road_load_f0_n" in body:
        road_load = tuple(_get(data, path, "body", k, 0.0) for k in ("road_load_f0_n", "road_load_f1_n_per_mps", "road_load_f2_n_per_mps2"))
    else:
        for key in ("rolling_resistance", "drag_coefficient", "frontal_area_m2"):
            positive("body", key)
    charging_rpm = _get(data, path, "hybrid", "standstill_charging_speed_rpm", 2500.0)
    if motor is not None and charging_rpm * RAD_PER_S_PER_RPM < engine.idle_speed_radps - 1e-9:
        raise InputError(path, "[hybrid] standstill_charging_speed_rpm", f"{charging_rpm:g} rpm is below the engine's idle "
                         f"speed {engine.idle_speed_radps / RAD_PER_S_PER_RPM:g} rpm: the engine cannot charge there")
    min_rpm = data["engine"].get("min_speed_rpm")
    if min_rpm is not None and motor is None:
        raise InputError(path, "[engine] min_speed_rpm", "applies to a hybrid (whose engine can stay decoupled); a "
                         "conventional car slips its clutch below idle")
    if min_rpm is not None and data.get("hybrid", {}).get("standstill_charging", True) and min_rpm > charging_rpm:
        raise InputError(path, "[engine] min_speed_rpm", f"{min_rpm:g} rpm is above the standstill charging speed "
                         f"{charging_rpm:g} rpm, which would switch standstill charging off: raise that speed or set "
                         "[hybrid] standstill_charging = false")
    share = _get(data, path, "hybrid", "recuperation_share", 1.0 / 3.0)
    if not 0 <= share <= 1:
        raise InputError(path, "[hybrid] recuperation_share", f"{share} is not in [0, 1]")
    return Vehicle(
        name=str(data.get("name", path.stem)), mass_kg=positive("body", "mass_kg"),
        wheel_radius_m=positive("wheels", "radius_m"), wheel_inertia_kg_m2=_get(data, path, "wheels", "inertia_kg_m2"),
        gear_ratios=ratios * final, driveline_efficiency=eff, engine=engine, motor=motor, battery=battery,
        motor_ratio=_get(data, path, "motor", "ratio", 1.0) if motor else 1.0,
        rolling_resistance=float(body.get("rolling_resistance", 0.0)), drag_coefficient=float(body.get("drag_coefficient", 0.0)),
        frontal_area_m2=float(body.get("frontal_area_m2", 0.0)), road_load_n=road_load,
        extra_inertia_kg_m2=_get(data, path, "driveline", "clutch_inertia_kg_m2", 0.0), efficiency_map=eff_map,
        braking_losses=data.get("driveline", {}).get("braking_rule", "losses") == "losses",
        recuperation_share=share,
        standstill_charging_speed_radps=_get(data, path, "hybrid", "standstill_charging_speed_rpm", 2500.0) * RAD_PER_S_PER_RPM,
        auxiliary_power_w=_get(data, path, "battery", "auxiliary_power_w", 0.0) if battery else 0.0,
        standstill_charging=bool(data.get("hybrid", {}).get("standstill_charging", True)),
        engine_min_speed_radps=(None if "min_speed_rpm" not in data["engine"]
                                else float(data["engine"]["min_speed_rpm"]) * RAD_PER_S_PER_RPM),
        path=path, sources=dict(data.get("sources", {})), source_data=copy.deepcopy(data),
        reference=_reference(data, path),
    )


def _reference(data: dict, path: Path) -> str | None:
    """The [reference] vehicle as a shipped name or a resolved file path, checked to exist."""
    name = data.get("reference", {}).get("vehicle")
    if name is None:
        return None
    if not Path(name).suffix:
        if not (MAPS_DIR / f"{name}.toml").exists():
            raise InputError(path, "[reference] vehicle", f"'{name}' is no shipped vehicle (there are {Vehicle.names()}) "
                             "and no .toml file")
        return name
    for base in (Path(path).parent, MAPS_DIR):
        candidate = (base / name).resolve()
        if candidate.is_file():
            return str(candidate)
    raise InputError(path, "[reference] vehicle", f"names '{name}', which does not exist (looked beside the vehicle file "
                     f"and in {MAPS_DIR})")


def _positive(data, path, section, key, default=None):
    v = _get(data, path, section, key, default)
    if v <= 0:
        raise InputError(path, f"[{section}] {key}", f"{v} must be positive")
    return v

