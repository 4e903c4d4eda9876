"""The drone's flight layer on MAVSDK (v4, native, asyncio).

Positions are in the project world frame (ENU, metres, origin at the autopilot's home);
yaw is the compass heading of the camera (0 = north, 90 = east — the autopilot's own yaw).
Waypoints are flown in Offboard with a position setpoint that moves toward the goal at the
commanded speed (a "carrot"), so speed is ours to choose whatever the autopilot's cruise
speed is. Every step waits on telemetry, never on fixed sleeps, and has a timeout; telemetry
that stops for ``link_timeout_s`` is a lost link, and a battery under ``min_battery_pct`` ends
the flight: either way the vehicle is told to return (or land) and :class:`FlightError` says why.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from dataclasses import dataclass
from typing import Awaitable, Callable

import numpy as np

from flynerf.shared.geodesy import origin_from_fix
from flynerf.shared.geometry import ned_from_world, world_from_ned
from flynerf.shared.messages import CapturePose

# MAVSDK (its native server) is imported when a flight connects: the rest of onboard imports without it.

__all__ = ["FlightConfig", "FlightError", "Flight", "VehicleState"]

log = logging.getLogger(__name__)


class FlightError(RuntimeError):
    """A flight step that failed; the text says which step and why."""


@dataclass(frozen=True)
class FlightConfig:
    address: str = "udpin://0.0.0.0:14540"
    connect_timeout_s: float = 15.0
    health_timeout_s: float = 30.0
    takeoff_timeout_s: float = 30.0
    waypoint_timeout_s: float = 60.0
    land_timeout_s: float = 60.0
    position_tolerance_m: float = 0.2
    yaw_tolerance_deg: float = 5.0
    settle_s: float = 0.3
    """how long the vehicle must stay within tolerance for a waypoint to count as reached"""
    still_mps: float | None = None
    """when set, a waypoint counts as reached only while the vehicle is also this slow (a photo
    taken in a hover, not on the way in). The loopback demo sets 0.1: the simulated vehicle is
    slower than that only once it sits on its waypoint, so a seed's survey photos are taken at
    the same poses in every run (the first waypoint, reached from the take-off, was otherwise
    caught 31 mm short in one run of four)"""
    link_timeout_s: float = 2.0
    min_battery_pct: float = 20.0
    speed_mps: float = 2.0
    setpoint_hz: float = 20.0


@dataclass
class VehicleState:
    """The latest telemetry, in the world frame."""

    t_s: float = 0.0  # local monotonic time it arrived
    position_m: np.ndarray | None = None
    velocity_mps: np.ndarray | None = None
    yaw_deg: float = 0.0
    battery_pct: float = 100.0
    armed: bool = False
    in_air: bool = False
    flight_mode: str = ""
    origin_lla: tuple[float, float, float] | None = None
    """the world origin's latitude, longitude, altitude (AMSL), from a global fix taken while the
    vehicle is slow (so that the global and the local position describe the same moment)"""


class Flight:
    """One vehicle through MAVSDK; ``async with Flight(cfg) as f:`` connects and cleans up."""

    def __init__(self, cfg: FlightConfig = FlightConfig()):
        self.cfg = cfg
        self.state = VehicleState()
        self._mavsdk = None
        self._tasks: list[asyncio.Task] = []
        self.system = None

    async def __aenter__(self) -> "Flight":
        await self.connect()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    # -- connection and telemetry

    async def connect(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self._mavsdk.__aenter__()
        await self._mavsdk.add_any_connection(self.cfg.address)
        self.system = await self._mavsdk.first_autopilot(timeout_s=self.cfg.connect_timeout_s)
        if self.system is None:
            raise FlightError(f"connect: no autopilot on {self.cfg.address} within {self.cfg.connect_timeout_s} s")
        self.action = ActionAsync(self.system)
        self.telemetry = TelemetryAsync(self.system)
        self.offboard = OffboardAsync(self.system)
        self._tasks = [asyncio.create_task(c) for c in (self._watch_position(), self._watch_attitude(),
                                                        self._watch_battery(), self._watch_armed(),
                                                        self._watch_in_air(), self._watch_mode(),
                                                        self._watch_global())]

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks = []
        if self._mavsdk is not None:
            await self._mavsdk.__aexit__(None, None, None)
            self._mavsdk = None

    async def _watch_position(self) -> None:
        async for pv in self.telemetry.subscribe_position_velocity_ned():
            p, v = pv.position, pv.velocity
            self.state.position_m = world_from_ned([p.north_m, p.east_m, p.down_m])
            self.state.velocity_mps = world_from_ned([v.north_m_s, v.east_m_s, v.down_m_s])
            self.state.t_s = time.monotonic()

    async def _watch_global(self) -> None:
        async for g in self.telemetry.subscribe_position():
            s = self.state
            if s.position_m is None or s.velocity_mps is None or time.monotonic() - s.t_s > 0.25:
                continue
            if not all(math.isfinite(x) for x in (g.latitude_deg, g.longitude_deg, g.absolute_altitude_m)):
                continue
            if float(np.linalg.norm(s.velocity_mps)) > 1.0:
                continue
            n, e, d = ned_from_world(s.position_m)
            s.origin_lla = origin_from_fix(n, e, d, g.latitude_deg, g.longitude_deg, g.absolute_altitude_m)

    async def _watch_attitude(self) -> None:
        async for h in self.telemetry.subscribe_heading():
            self.state.yaw_deg = h.heading_deg

    async def _watch_battery(self) -> None:
        async for b in self.telemetry.subscribe_battery():
            if b.remaining_percent == b.remaining_percent:  # not NaN
                self.state.battery_pct = b.remaining_percent

    async def _watch_armed(self) -> None:
        async for a in self.telemetry.subscribe_armed():
            self.state.armed = a

    async def _watch_mode(self) -> None:
        async for m in self.telemetry.subscribe_flight_mode():
            self.state.flight_mode = str(getattr(m, "name", m)).split(".")[-1]

    async def _watch_in_air(self) -> None:
        async for a in self.telemetry.subscribe_in_air():
            self.state.in_air = a

    def _check(self, step: str) -> None:
        """Raise FlightError on lost link or low battery (the caller then returns home)."""
        age = time.monotonic() - self.state.t_s
        if self.state.t_s and age > self.cfg.link_timeout_s:
            raise FlightError(f"{step}: lost link (no telemetry for {age:.1f} s)")
        if self.state.battery_pct < self.cfg.min_battery_pct:
            raise FlightError(f"{step}: battery at {self.state.battery_pct:.0f}% (< {self.cfg.min_battery_pct:.0f}%)")

    async def _wait(self, step: str, pred: Callable[[], bool], timeout_s: float, settle_s: float = 0.0) -> None:
        deadline = time.monotonic() + timeout_s
        since = None
        while True:
            self._check(step)
            if pred():
                since = since or time.monotonic()
                if time.monotonic() - since >= settle_s:
                    return
            else:
                since = None
            if time.monotonic() > deadline:
                raise FlightError(f"{step}: not done within {timeout_s:.0f} s")
            await asyncio.sleep(0.02)

    # -- steps

    async def _call(self, step: str, coro: Awaitable) -> None:
        try:
            await coro
        except Exception as e:  # MAVSDK raises one error type per plugin; keep its reason
            self._check(step)  # a timeout because the link is gone says so
            raise FlightError(f"{step}: refused by the autopilot ({type(e).__name__}: {e})") from e

    async def wait_healthy(self) -> None:
        async def healthy():
            async for ok in self.telemetry.subscribe_health_all_ok():
                if ok:
                    return

        try:
            await asyncio.wait_for(healthy(), self.cfg.health_timeout_s)
        except asyncio.TimeoutError:
            raise FlightError(f"health: the vehicle was not ready within {self.cfg.health_timeout_s:.0f} s") from None
        await self._wait("telemetry", lambda: self.state.position_m is not None, self.cfg.health_timeout_s)

    async def takeoff(self, alt_m: float) -> None:
        await self.wait_healthy()
        await self._call("set takeoff altitude", self.action.set_takeoff_altitude(float(alt_m)))
        await self._call("arm", self.action.arm())
        await self._call("takeoff", self.action.takeoff())
        await self._wait("takeoff", lambda: self.state.position_m[2] > alt_m - 0.15, self.cfg.takeoff_timeout_s)

    async def _offboard_on(self) -> None:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw

        if self.state.flight_mode == "OFFBOARD":
            return
        p = ned_from_world(self.state.position_m)
        await self._call("offboard setpoint", self.offboard.set_position_ned(PositionNedYaw(*map(float, p), self.state.yaw_deg)))
        await self._call("offboard start", self.offboard.start())
        await self._wait("offboard start", lambda: self.state.flight_mode == "OFFBOARD", 5.0)

    async def goto(self, position_m, yaw_deg: float, speed_mps: float | None = None) -> float:
        """Fly to a world position and heading; returns the position error when reached."""
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw

        goal = np.asarray(position_m, dtype=float)
        speed = speed_mps or self.cfg.speed_mps
        await self._offboard_on()
        carrot = self.state.position_m.copy()
        period = 1.0 / self.cfg.setpoint_hz
        deadline = time.monotonic() + self.cfg.waypoint_timeout_s
        since = None
        step = f"waypoint {goal.round(2).tolist()}"
        while True:
            self._check(step)
            if self.state.flight_mode != "OFFBOARD":
                raise FlightError(f"{step}: the vehicle left offboard (now {self.state.flight_mode or 'unknown'})")
            d = goal - carrot
            n = float(np.linalg.norm(d))
            carrot = goal.copy() if n <= speed * period else carrot + d / n * speed * period
            ned = ned_from_world(carrot)
            await self._call(step, self.offboard.set_position_ned(PositionNedYaw(*map(float, ned), float(yaw_deg))))
            err = float(np.linalg.norm(self.state.position_m - goal))
            yaw_err = abs((self.state.yaw_deg - yaw_deg + 180) % 360 - 180)
            if err < self.cfg.position_tolerance_m and yaw_err < self.cfg.yaw_tolerance_deg and self._still():
                since = since or time.monotonic()
                if time.monotonic() - since >= self.cfg.settle_s:
                    return err
            else:
                since = None
            if time.monotonic() > deadline:
                why = f"error {err:.2f} m"
                if yaw_err >= self.cfg.yaw_tolerance_deg:
                    why += f", heading {self.state.yaw_deg:.1f} deg, {yaw_err:.1f} off (tolerance {self.cfg.yaw_tolerance_deg:g})"
                if not self._still():
                    v = self.state.velocity_mps
                    why += (", no velocity telemetry" if v is None else
                            f", speed {np.linalg.norm(v):.2f} m/s over the still limit {self.cfg.still_mps:g}")
                raise FlightError(f"{step}: not reached within {self.cfg.waypoint_timeout_s:.0f} s ({why})")
            await asyncio.sleep(period)

    def _still(self) -> bool:
        v = self.state.velocity_mps
        return self.cfg.still_mps is None or (v is not None and float(np.linalg.norm(v)) <= self.cfg.still_mps)

    async def fly_poses(self, poses: list[CapturePose], on_reached=None, speed_mps: float | None = None) -> list[float]:
        """Fly capture poses in order; ``on_reached(i, pose)`` is awaited at each. Any error
        ends the flight with a return home (:meth:`abort`), and is raised."""
        errors = []
        try:
            for i, pose in enumerate(poses):
                errors.append(await self.goto(pose.position_m, pose.yaw_deg, speed_mps))
                if on_reached is not None:
                    await on_reached(i, pose)
        except Exception:  # the autopilot, or whatever on_reached does (the camera, the pose source, the store)
            await self.abort()
            raise
        return errors

    async def _offboard_off(self) -> None:
        """Stop offboard control if it is on, so that a mode command is not overridden; never raises."""
        with contextlib.suppress(Exception):
            if await self.offboard.is_active():
                await asyncio.wait_for(self.offboard.stop(), 3.0)

    async def hold(self) -> None:
        """Hover where the vehicle is (offboard stopped, the autopilot's hold mode)."""
        await self._offboard_off()
        await self._call("hold", self.action.hold())
        await self._wait("hold", lambda: self.state.flight_mode == "HOLD", 5.0)

    async def return_home(self) -> None:
        """Return to launch and land there, until disarmed on the ground."""
        await self._offboard_off()
        await self._call("return", self.action.return_to_launch())
        far = float(np.linalg.norm(self.state.position_m[:2])) if self.state.position_m is not None else 0.0
        await self._wait("return and land", lambda: not self.state.armed,
                         self.cfg.land_timeout_s + far / max(self.cfg.speed_mps, 0.5) + 10.0)

    async def land(self) -> None:
        await self._offboard_off()
        await self._call("land", self.action.land())
        await self._wait("land", lambda: not self.state.armed, self.cfg.land_timeout_s)

    async def abort(self, confirm_s: float = 5.0) -> str:
        """After any failure: command return to launch, else land, each confirmed by the
        vehicle's own telemetry (its mode, or disarmed on the ground) within ``confirm_s``.
        Returns what was confirmed ('RETURN_TO_LAUNCH', 'LAND', 'DISARMED', or '' when the
        vehicle confirmed neither: logged as an error). A vehicle already returning, landing or
        disarmed is left as it is (a second abort commands nothing). Never raises."""
        for name, call, modes in (("return", self.action.return_to_launch, ("RETURN_TO_LAUNCH", "LAND")),
                                  ("land", self.action.land, ("LAND",))):
            if not self.state.armed or self.state.flight_mode in ("RETURN_TO_LAUNCH", "LAND"):
                mode = "DISARMED" if not self.state.armed else self.state.flight_mode
                log.warning("flight aborted: the vehicle is in %s", mode)
                return mode
            await self._offboard_off()
            try:
                await asyncio.wait_for(call(), 3.0)
                deadline = time.monotonic() + confirm_s  # not _wait: a low battery or a lost link must not stop this
                while self.state.armed and self.state.flight_mode not in modes:
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"mode {self.state.flight_mode or 'unknown'} after {confirm_s:.0f} s")
                    await asyncio.sleep(0.05)
            except Exception as e:
                log.warning("abort: %s not confirmed (%s)", name, e)
                continue
            mode = "DISARMED" if not self.state.armed else self.state.flight_mode
            log.warning("flight aborted: %s commanded, the vehicle is in %s", name, mode)
            return mode
        log.error("abort: neither return nor land was confirmed (mode %s, armed %s)",
                  self.state.flight_mode or "unknown", self.state.armed)
        return ""
