"""The long-running onboard agent: survey, then wait for capture plans and fly them.

States, published as :class:`Status` (with the current flight id and its last stored seq):

``starting`` -> (``recovering``: found in the air at start — a restart mid-flight — so the
vehicle is told to hold, then to land) -> ``takeoff`` -> ``survey`` -> ``landing`` ->
``waiting_plan`` -> ``takeoff`` -> ``capturing`` -> ``landing`` -> ``waiting_plan`` ... ;
``aborted`` (with the reason) when a flight fails, after which plans are taken again once the
vehicle is on the ground. A completed survey leaves a marker in the store, so a restarted
agent goes straight to waiting for plans; an interrupted one is flown again (its frames so far
stay stored, new ones continue the sequence).

Plans arrive as Zenoh queries on the drone's plan key and are answered at once: refused with
the reason (see :mod:`.plans`; also "busy" while a flight is under way), or accepted and
queued for the flight loop. A plan's frames are stored and streamed as flight ``plan_id``.
Telemetry is published at ``telemetry_hz`` for the ground station (its route starts where
the drone is).
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from dataclasses import dataclass

from flynerf.shared import geometry
from flynerf.shared.messages import CapturePlan, CapturePose, Intrinsics, PlanReply, Telemetry
from flynerf.shared.states import FLIGHT_ENDED, DroneState

from . import sdnotify
from .agent import Agent, CameraFn
from .flight import Flight, FlightError
from .link import DroneLink
from .plans import PlanGate
from .pose import PoseBuffer
from .stream import FrameStreamer

__all__ = ["ServiceConfig", "AgentService"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServiceConfig:
    drone_id: str = "drone1"
    survey_flight_id: str = "survey"
    survey_alt_m: float | None = None  #: take-off altitude (default: the first pose's)
    survey_speed_mps: float = 3.0
    telemetry_hz: float = 2.0
    exit_after_plans: int = 0  #: stop after this many flown plans (0 = run until stopped)
    hold_for_plan_s: float = 0.0
    """after the survey, hover where it ended and wait this long for a plan, then return and land
    (a plan refused, or the battery at its reserve, ends the wait sooner); 0: land after the survey"""


class AgentService:
    def __init__(self, cfg: ServiceConfig, flight: Flight, poses: PoseBuffer, camera: CameraFn,
                 intrinsics: Intrinsics, link: DroneLink, streamer: FrameStreamer, gate: PlanGate,
                 survey: list[CapturePose] | None = None, pose_source_name: str = "telemetry"):
        self.cfg = cfg
        self.flight = flight
        self.link = link
        self.streamer = streamer
        self.gate = gate
        self.survey = survey
        self.agent = Agent(flight, poses, camera, intrinsics, streamer, pose_source_name=pose_source_name)
        self.plans_flown = 0
        self._busy = threading.Lock()
        self._flying = ""
        self._queue: asyncio.Queue[CapturePlan] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._holding = False
        self._refused_while_holding = ""  #: an authentic plan refused while hovering: the wait ends
        link.plan_handler = self.on_plan

    # -- plans (called on the link's thread)

    def on_plan(self, plan: CapturePlan) -> PlanReply:
        with self._busy:
            if self._loop is None:
                return PlanReply(self.cfg.drone_id, plan.plan_id, False, f"busy: {self.streamer.state}")
            if self._flying or (self._queue is not None and not self._queue.empty()):
                return PlanReply(self.cfg.drone_id, plan.plan_id, False, f"busy: flying {self._flying or 'a queued plan'}")
            if self.streamer.state not in FLIGHT_ENDED:
                return PlanReply(self.cfg.drone_id, plan.plan_id, False, f"busy: {self.streamer.state}")
            v = self.flight.state
            if self.streamer.state == DroneState.ABORTED and (v.armed or v.in_air):
                return PlanReply(self.cfg.drone_id, plan.plan_id, False,
                                 f"aborted: the vehicle is not yet disarmed on the ground (armed {v.armed}, in air {v.in_air})")
            reason = self.gate.check(plan, start_m=v.position_m, battery_pct=v.battery_pct, airborne=bool(v.in_air))
            if reason:
                log.warning("plan %s refused: %s", plan.plan_id, reason)
                if self._holding and self.gate.last_refusal_authentic:  # the station's own plan: no use waiting
                    self._refused_while_holding = reason
                return PlanReply(self.cfg.drone_id, plan.plan_id, False, reason)
            self.gate.accept(plan)
            self._flying = plan.plan_id
            self._loop.call_soon_threadsafe(self._queue.put_nowait, plan)
        log.info("plan %s accepted: %d poses", plan.plan_id, len(plan.poses))
        return PlanReply(self.cfg.drone_id, plan.plan_id, True, f"accepted: {len(plan.poses)} poses")

    # -- the flight loop

    def _state(self, state: str, message: str = "") -> None:
        self.agent._state(state, message)  # published and logged
        sdnotify.notify(STATUS=f"{state} {message}".strip())

    async def _watchdog(self, period_s: float) -> None:
        """Feed systemd's watchdog from the event loop: if the loop hangs, systemd restarts us
        (and the restarted agent holds and lands the vehicle)."""
        while True:
            sdnotify.notify(WATCHDOG="1")
            await asyncio.sleep(period_s)

    async def _telemetry(self) -> None:
        period = 1.0 / self.cfg.telemetry_hz
        while True:
            s = self.flight.state
            if s.position_m is not None:
                q = geometry.quat_from_matrix(geometry.level_body2world(math.radians(s.yaw_deg)))
                vel = s.velocity_mps if s.velocity_mps is not None else (0.0, 0.0, 0.0)
                self.link.publish_telemetry(Telemetry(
                    self.cfg.drone_id, time.time(), tuple(map(float, s.position_m)), tuple(map(float, vel)),
                    tuple(map(float, q)), float(s.battery_pct), bool(s.armed), bool(s.in_air), s.flight_mode or "unknown",
                    s.origin_lla))
            await asyncio.sleep(period)

    async def recover(self) -> bool:
        """At start: if the vehicle is already flying (we restarted mid-flight), hold, then land."""
        await self.flight.wait_healthy()
        await asyncio.sleep(0.5)  # let in-air / armed telemetry arrive
        if not (self.flight.state.in_air or self.flight.state.armed):
            return False
        self._state(DroneState.RECOVERING, "restarted in flight: holding, then landing")
        log.warning("restarted while in flight: commanding hold, then land")
        try:
            await self.flight._call("hold", self.flight.action.hold())
        except FlightError as e:
            log.warning("hold refused: %s", e)
        await self.flight.land()
        return True

    async def _fly(self, flight_id: str, poses: list[CapturePose], state: str, speed: float, alt: float | None,
                   takeoff: bool = True, land: bool = True):
        self.streamer.flight_id = flight_id
        self.streamer.planned = sum(p.capture for p in poses)
        alt_m = alt if alt is not None else float(poses[0].position_m[2])
        rep = await self.agent.fly_and_capture(poses, alt_m, state=state, speed_mps=speed, takeoff=takeoff, land=land)
        if rep.error:
            log.error("%s %s ended: %s", state, flight_id, rep.error)
        else:
            log.info("%s %s: %d/%d poses, %d frames", state, flight_id, rep.reached, rep.waypoints, rep.frames)
        return rep

    async def _hold(self, stop: asyncio.Event) -> CapturePlan | None:
        """Hover for a plan up to ``hold_for_plan_s``: the plan, or None once the wait ended (no
        plan in time, an authentic plan refused, the battery at its reserve, the agent stopping)
        and the vehicle returned and landed. The wait and the decision are in the status."""
        limit, t0 = self.cfg.hold_for_plan_s, time.monotonic()
        energy = self.gate.policy.energy
        with self._busy:
            self._holding, self._refused_while_holding = True, ""
        try:
            while True:
                waited, battery = time.monotonic() - t0, self.flight.state.battery_pct
                why = ""
                if self._refused_while_holding:
                    why = f"the plan was refused ({self._refused_while_holding})"
                elif energy is not None and battery <= energy.reserve_pct:
                    why = f"battery at {battery:.0f}%, the {energy.reserve_pct:g}% reserve"
                elif waited >= limit:
                    why = f"no plan within {limit:.0f} s"
                elif stop.is_set():
                    why = "the agent is stopping"
                if why:
                    break
                self._state(DroneState.HOLDING, f"holding for a plan: {5 * int(waited // 5)} of {limit:.0f} s, "
                                                f"battery {battery:.0f}%")
                try:
                    return await asyncio.wait_for(self._queue.get(), timeout=min(1.0, limit - waited))
                except asyncio.TimeoutError:
                    continue
        finally:
            with self._busy:
                self._holding = False
        log.warning("holding ended: %s: returning to land", why)
        self._state(DroneState.LANDING, f"{why}: returning to land")
        try:
            await self.flight.return_home()
        except Exception as e:  # the vehicle made safe whatever failed
            mode = await self.flight.abort()
            self._state(DroneState.ABORTED, f"{why}; return failed: {e} (vehicle: {mode or 'not confirmed'})")
            return None
        self._state(DroneState.WAITING_PLAN, f"{why}: returned and landed")
        return None

    async def run(self, stop: asyncio.Event) -> None:
        self._queue = asyncio.Queue()
        tele = asyncio.create_task(self._telemetry())
        period = sdnotify.watchdog_period_s()
        dog = asyncio.create_task(self._watchdog(period)) if period else None
        try:
            self._state(DroneState.STARTING)
            sdnotify.notify(READY="1")
            try:
                await self.recover()
            except FlightError as e:
                self._state(DroneState.ABORTED, str(e))
                return
            marker = self.streamer.store.root / f"{self.cfg.survey_flight_id}.done"
            hold = self.cfg.hold_for_plan_s > 0
            airborne = False
            if self.survey and not marker.exists():
                with self._busy:  # plans are taken from the moment the survey holds
                    self._loop = asyncio.get_running_loop()
                rep = await self._fly(self.cfg.survey_flight_id, self.survey, DroneState.SURVEY, self.cfg.survey_speed_mps,
                                      self.cfg.survey_alt_m, land=not hold)
                if rep.error:
                    return
                marker.write_text(f"{rep.frames} frames\n")
                airborne = hold
            with self._busy:
                self._loop = asyncio.get_running_loop()
            first = await self._hold(stop) if airborne else None
            if first is None and not airborne:
                self._state(DroneState.WAITING_PLAN)
            while first is not None or not stop.is_set():
                plan, airborne, first = first, first is not None, None  # one taken while hovering: flown from there
                if plan is None:
                    get = asyncio.create_task(self._queue.get())
                    halt = asyncio.create_task(stop.wait())
                    done, _ = await asyncio.wait({get, halt}, return_when=asyncio.FIRST_COMPLETED)
                    if get not in done:
                        get.cancel()
                        break
                    halt.cancel()
                    plan = get.result()
                rep = await self._fly(plan.plan_id, list(plan.poses), DroneState.CAPTURING, plan.speed_mps, None,
                                      takeoff=not airborne)
                self.plans_flown += 1
                with self._busy:
                    self._flying = ""
                if not rep.error:
                    self._state(DroneState.WAITING_PLAN)
                if self.cfg.exit_after_plans and self.plans_flown >= self.cfg.exit_after_plans:
                    break
        finally:
            tele.cancel()
            if dog is not None:
                dog.cancel()
            sdnotify.notify(STOPPING="1")
            self.streamer.publish_status()
