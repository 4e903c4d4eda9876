"""A simulated multicopter autopilot that the real MAVSDK flies over MAVLink (pymavlink).

It speaks enough PX4 for MAVSDK's Action, Telemetry, Offboard and Mocap plugins: HEARTBEAT
with PX4 custom modes from (sysid, compid 1), AUTOPILOT_VERSION and HOME_POSITION on request,
telemetry streams (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE, ATTITUDE_QUATERNION,
SYS_STATUS with sensor health, BATTERY_STATUS, EXTENDED_SYS_STATE, GPS_RAW_INT), a
COMMAND_ACK for every command (UNSUPPORTED for the ones it does not know), arm/disarm,
takeoff (altitude from the MIS_TAKEOFF_ALT parameter), land, return, hold, DO_SET_MODE,
DO_REPOSITION (goto), SET_MESSAGE_INTERVAL, Offboard position setpoints, and mocap input
(VISION_POSITION_ESTIMATE, ODOMETRY). It refuses what PX4 refuses: OFFBOARD without a setpoint
in the last 0.5 s, arming outside the geofence or on an empty battery, takeoff while disarmed.

Kinematics are simple (a point mass that accelerates toward its target with capped speed and
acceleration, yaw at a capped rate, an approach ending on the target itself), on the vehicle's
own clock; the battery drains with flight time; wind and pose noise can be added to what it
reports.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY and extension fields need MAVLink 2

import numpy as np
from pymavlink import mavutil

from flynerf.shared.energy import EnergyModel
from flynerf.shared.geodesy import global_to_ned, ned_to_global

__all__ = ["VehicleConfig", "SimVehicle", "PX4_MODES", "body2world_from_ned_yaw", "config_for_volume"]

mav = mavutil.mavlink

#: PX4 custom_mode = (main << 16) | (sub << 24)
PX4_MODES = {
    "POSCTL": 3 << 16,
    "OFFBOARD": 6 << 16,
    "READY": (4 << 16) | (1 << 24),
    "TAKEOFF": (4 << 16) | (2 << 24),
    "HOLD": (4 << 16) | (3 << 24),
    "MISSION": (4 << 16) | (4 << 24),
    "RTL": (4 << 16) | (5 << 24),
    "LAND": (4 << 16) | (6 << 24),
}
_MODE_OF = {v: k for k, v in PX4_MODES.items()}
_SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x10000 | 0x200000 | 0x10000000  # gyro accel mag baro gps rc ahrs prearm


@dataclass
class VehicleConfig:
    sysid: int = 1
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0  #: lat/lon/alt of the local frame's origin (the world origin)
    start_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: where it stands at power-on: its home
    max_speed_mps: float = 5.0
    max_accel_mps2: float = 3.0
    max_climb_mps: float = 2.0
    max_yaw_rate_dps: float = 90.0
    takeoff_alt_m: float = 2.5
    geofence_ned_min: tuple[float, float, float] = (-100.0, -100.0, -60.0)
    geofence_ned_max: tuple[float, float, float] = (100.0, 100.0, 1.0)
    battery_s: float = 1200.0  #: hover time on a full battery (shared.energy.EnergyModel.full_s)
    battery_s_per_m: float = 0.2  #: each metre flown costs this many seconds of hover on top
    battery_start: float = 1.0  #: the charge at power-on (0..1)
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose_noise_m: float = 0.0
    rate_hz: float = 50.0
    seed: int = 0


def config_for_volume(lo, hi, **kw) -> VehicleConfig:
    """A vehicle whose geofence is the world (ENU) box ``lo``..``hi`` (ground level allowed,
    to take off and land)."""
    return VehicleConfig(geofence_ned_min=(float(lo[1]), float(lo[0]), -float(hi[2])),
                         geofence_ned_max=(float(hi[1]), float(hi[0]), 1.0), **kw)


@dataclass
class _State:
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # NED
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0  # rad, from north
    armed: bool = False
    mode: str = "HOLD"
    target: np.ndarray | None = None
    target_yaw: float | None = None
    battery: float = 1.0
    landed: bool = True


def body2world_from_ned_yaw(ned, yaw: float) -> np.ndarray:
    """Body (FLU) -> world (ENU) of a level vehicle at NED position ``ned`` with heading
    ``yaw`` (rad from north)."""
    from flynerf.shared import geometry

    t = np.eye(4)
    t[:3, :3] = geometry.level_body2world(yaw)
    t[:3, 3] = geometry.world_from_ned(ned)
    return t


class SimVehicle:
    """One vehicle on one UDP port; ``start()`` runs it on a thread, ``stop()`` ends it."""

    def __init__(self, mavsdk_port: int, cfg: VehicleConfig = VehicleConfig(), host: str = "127.0.0.1"):
        self.cfg = cfg
        self.port = mavsdk_port
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{mavsdk_port}", source_system=cfg.sysid,
                                               source_component=1, dialect="common")
        self.s = _State()
        self.s.pos = np.array(cfg.start_ned, dtype=float)
        self.s.battery = float(cfg.battery_start)
        self.energy = EnergyModel(cfg.battery_s, cfg.battery_s_per_m, reserve_pct=0.0)
        self.sim_time_s = 0.0
        self.params = {"MIS_TAKEOFF_ALT": float(cfg.takeoff_alt_m)}
        self.last_setpoint_s = -1e9
        self.offboard_setpoint: np.ndarray | None = None
        self.mocap: tuple[float, np.ndarray] | None = None
        self.silent = threading.Event()  # set: stop sending anything (a vehicle gone quiet)
        self.commands: list[tuple[int, int]] = []  # (command, result) log
        self._intervals: dict[int, float] = {}
        self._last_sent: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = np.random.default_rng(cfg.seed)
        self._lock = threading.Lock()

    # -- lifecycle

    def start(self) -> "SimVehicle":
        self._thread = threading.Thread(target=self._run, name=f"sim-vehicle-{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.conn.close()

    def __enter__(self) -> "SimVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def true_pose_ned(self) -> tuple[np.ndarray, float]:
        with self._lock:
            return self.s.pos.copy(), self.s.yaw

    def true_body2world(self) -> np.ndarray:
        """The true body (FLU) pose in the world frame (ENU, origin at home), 4x4."""
        return body2world_from_ned_yaw(*self.true_pose_ned())

    def serve_truth(self, port: int, host: str = "127.0.0.1") -> int:
        """Answer truth requests on UDP ``host:port`` (0 = any free port; returns the port):
        any datagram gets back msgpack ``[sim_time_s, north, east, down, yaw_rad]`` — the
        simulated camera in another process renders at this pose."""
        import socket

        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, port))
        sock.settimeout(0.2)
        self._truth_sock = sock

        def serve():
            import msgpack

            while not self._stop.is_set():
                try:
                    _, addr = sock.recvfrom(64)
                except (TimeoutError, OSError):
                    continue
                ned, yaw = self.true_pose_ned()
                sock.sendto(msgpack.packb([self.sim_time_s, *map(float, ned), float(yaw)]), addr)
            sock.close()

        threading.Thread(target=serve, name=f"sim-truth-{port}", daemon=True).start()
        return sock.getsockname()[1]

    # -- main loop

    def _run(self) -> None:
        dt = 1.0 / self.cfg.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._receive()
            with self._lock:
                self._physics(dt)
            if not self.silent.is_set():
                self._send_streams()
            self.sim_time_s += dt
            next_t += dt
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _due(self, msg_id: int, default_hz: float) -> bool:
        hz = self._intervals.get(msg_id, default_hz)
        if hz <= 0:
            return False
        last = self._last_sent.get(msg_id, -1e9)
        if self.sim_time_s - last >= 1.0 / hz - 1e-9:
            self._last_sent[msg_id] = self.sim_time_s
            return True
        return False

    # -- physics

    def _arrives(self, dt: float) -> bool:
        """Whether this step ends the approach on the target itself: with no wind, once the target
        is nearer than the braking profile's step (2 a dt^2, about 2 mm at 50 Hz). Without it the
        point mass crept up on its target and then hovered within half a millimetre of it, never
        on it; the survey's photos were taken 23 to 36 mm short of their waypoints, where the
        moment of the photo left it, and two surveys of one seed differed by up to 8 mm. (The stop
        is one step from about 0.16 m/s, more than the acceleration cap allows, over a fraction of
        a millimetre.)"""
        s, c = self.s, self.cfg
        return not any(c.wind_mps) and float(np.linalg.norm(s.target - s.pos)) <= 2.0 * c.max_accel_mps2 * dt * dt

    def _physics(self, dt: float) -> None:
        s = self.s
        before = s.pos.copy()
        self._move(dt)
        if s.armed and not s.landed:  # the station's and the drone's model: hover time, and the metres flown on top
            s.battery = max(0.0, s.battery - self.energy.pct(dt, float(np.linalg.norm(s.pos - before))) / 100.0)

    def _move(self, dt: float) -> None:
        s, c = self.s, self.cfg
        if s.mode == "OFFBOARD":
            if self.sim_time_s - self.last_setpoint_s > 0.5:
                s.mode, s.target = "HOLD", s.pos.copy()  # PX4's offboard failsafe
            elif self.offboard_setpoint is not None:
                s.target, s.target_yaw = self.offboard_setpoint[:3].copy(), self.offboard_setpoint[3]
        home_reached = s.mode == "RTL" and s.target is not None and np.linalg.norm(s.pos[:2] - s.target[:2]) < 0.3
        if s.mode == "LAND" or home_reached:
            if s.mode == "RTL":
                s.mode = "LAND"
            s.target = np.array([s.pos[0], s.pos[1], 0.0])
        if not s.armed or s.target is None:
            s.vel[:] = 0
        elif self._arrives(dt):
            s.pos, s.vel = s.target.astype(float), np.zeros(3)
        else:
            err = s.target - s.pos
            dist = np.linalg.norm(err)
            v_des = np.zeros(3) if dist < 1e-6 else err / dist * min(c.max_speed_mps, math.sqrt(2 * c.max_accel_mps2 * dist))
            v_des[2] = np.clip(v_des[2], -c.max_climb_mps, c.max_climb_mps * (1.0 if s.mode != "LAND" else 0.5))
            dv = v_des - s.vel
            n = np.linalg.norm(dv)
            if n > c.max_accel_mps2 * dt:
                dv *= c.max_accel_mps2 * dt / n
            s.vel += dv
            s.pos += (s.vel + np.asarray(c.wind_mps) * (0 if s.landed else 1)) * dt
        if s.armed and s.target is not None and s.target_yaw is not None:
            # the heading turns at its capped rate whether the vehicle moves or holds its
            # position (a short hop ends before a half turn does)
            e = (s.target_yaw - s.yaw + math.pi) % (2 * math.pi) - math.pi
            step = math.radians(c.max_yaw_rate_dps) * dt
            s.yaw += float(np.clip(e, -step, step))
        if s.pos[2] >= 0:  # the ground
            s.pos[2] = 0.0
            s.vel[2] = min(s.vel[2], 0.0)
            if s.mode == "LAND" or (s.armed and s.mode != "TAKEOFF" and s.target is not None and s.target[2] >= 0):
                if s.armed and s.mode == "LAND":
                    s.armed, s.mode, s.target = False, "HOLD", None  # auto-disarm on landing
                s.landed = True
        else:
            s.landed = False
        if s.mode == "TAKEOFF" and s.target is not None and abs(s.pos[2] - s.target[2]) < 0.1:
            s.mode = "HOLD"

    # -- sending

    def _send_streams(self) -> None:
        m = self.conn.mav
        s, c = self.s, self.cfg
        t_ms = int(self.sim_time_s * 1000) & 0xFFFFFFFF
        with self._lock:
            pos = s.pos + (self._rng.normal(0, c.pose_noise_m, 3) if c.pose_noise_m > 0 else 0)
            vel, yaw = s.vel.copy(), s.yaw
            armed, mode, landed, battery = s.armed, s.mode, s.landed, s.battery
        if self._due(mav.MAVLINK_MSG_ID_HEARTBEAT, 2.0):
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, PX4_MODES[mode],
                             mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY)
        if self._due(mav.MAVLINK_MSG_ID_SYS_STATUS, 2.0):
            m.sys_status_send(_SENSORS, _SENSORS, _SENSORS, 200, 16000, -1, int(battery * 100), 0, 0, 0, 0, 0, 0)
        if self._due(mav.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0):
            m.battery_status_send(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500,
                                  [4000] * 4 + [65535] * 6, -1, -1, -1, int(battery * 100))
        if self._due(mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0):
            ls = mav.MAV_LANDED_STATE_ON_GROUND if landed else mav.MAV_LANDED_STATE_IN_AIR
            m.extended_sys_state_send(mav.MAV_VTOL_STATE_MC, ls)
        if self._due(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0):
            m.local_position_ned_send(t_ms, *pos, *vel)
        lat, lon, alt = ned_to_global(*pos, c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
        if self._due(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 30.0):
            m.global_position_int_send(t_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(-pos[2] * 1000),
                                       *(int(v * 100) for v in vel), int(math.degrees(yaw) % 360 * 100))
        if self._due(mav.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0):
            m.gps_raw_int_send(int(self.sim_time_s * 1e6), 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                               80, 80, 0, 0, 12)
        if self._due(mav.MAVLINK_MSG_ID_ATTITUDE, 30.0):
            m.attitude_send(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
        if self._due(mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 30.0):
            m.attitude_quaternion_send(t_ms, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2), 0.0, 0.0, 0.0)
        if self._due(mav.MAVLINK_MSG_ID_HOME_POSITION, 0.5):
            self._send_home()

    def _send_home(self) -> None:
        c = self.cfg
        n, e, d = c.start_ned
        lat, lon, alt = ned_to_global(n, e, d, c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
        self.conn.mav.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                         float(n), float(e), float(d), [1, 0, 0, 0], 0, 0, 0)

    def _send_version(self) -> None:
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        self.conn.mav.autopilot_version_send(caps, 0x010E0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                             1000 + self.cfg.sysid)

    # -- receiving

    def _receive(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if self.silent.is_set():
                continue
            kind = msg.get_type()
            handler = getattr(self, f"_on_{kind.lower()}", None)
            if handler is not None:
                handler(msg)

    def _ack(self, command: int, result: int) -> None:
        self.commands.append((command, result))
        self.conn.mav.command_ack_send(command, result)

    def _on_command_long(self, msg) -> None:
        self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7])

    def _on_command_int(self, msg) -> None:
        self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z], frame=msg.frame)

    def _command(self, cmd: int, p: list[float], frame: int | None = None) -> None:
        ok, denied, unsupported = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED, mav.MAV_RESULT_UNSUPPORTED
        s, c = self.s, self.cfg
        with self._lock:
            if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                if p[0] >= 0.5:
                    inside = np.all(s.pos >= c.geofence_ned_min) and np.all(s.pos <= c.geofence_ned_max)
                    if not inside or s.battery <= 0.05:
                        return self._ack(cmd, denied)
                    s.armed, s.target = True, s.pos.copy()
                else:
                    if not s.landed and p[1] != 21196:  # 21196: force
                        return self._ack(cmd, denied)
                    s.armed, s.target = False, None
                return self._ack(cmd, ok)
            if cmd == mav.MAV_CMD_NAV_TAKEOFF:
                if not s.armed:
                    return self._ack(cmd, denied)
                alt = self.params["MIS_TAKEOFF_ALT"] if math.isnan(p[6]) else p[6] - c.home_alt_m
                s.mode, s.target = "TAKEOFF", np.array([s.pos[0], s.pos[1], -abs(alt)])
                return self._ack(cmd, ok)
            if cmd == mav.MAV_CMD_NAV_LAND:
                if not s.armed:
                    return self._ack(cmd, denied)
                s.mode = "LAND"
                return self._ack(cmd, ok)
            if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                if not s.armed:
                    return self._ack(cmd, denied)
                s.mode, s.target = "RTL", np.array([c.start_ned[0], c.start_ned[1], min(s.pos[2], -5.0)])
                return self._ack(cmd, ok)
            if cmd == mav.MAV_CMD_DO_SET_MODE:
                mode = _MODE_OF.get((int(p[1]) << 16) | (int(p[2]) << 24))
                if mode is None:
                    return self._ack(cmd, unsupported)
                if mode == "OFFBOARD" and self.sim_time_s - self.last_setpoint_s > 0.5:
                    return self._ack(cmd, denied)  # PX4: no recent setpoint
                if mode == "HOLD":
                    s.target = s.pos.copy()
                if mode == "LAND" and not s.armed:
                    return self._ack(cmd, denied)
                s.mode = mode
                return self._ack(cmd, ok)
            if cmd == mav.MAV_CMD_DO_REPOSITION:
                if not s.armed or s.landed:
                    return self._ack(cmd, denied)
                lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
                n, e, d = global_to_ned(lat, lon, p[6], c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
                tgt = np.array([n, e, d])
                if not (np.all(tgt >= c.geofence_ned_min) and np.all(tgt <= c.geofence_ned_max)):
                    return self._ack(cmd, denied)
                s.mode, s.target = "HOLD", tgt
                if not math.isnan(p[3]):
                    s.target_yaw = p[3]
                return self._ack(cmd, ok)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            us = p[1]
            self._intervals[int(p[0])] = 0.0 if us < 0 else (1e6 / us if us > 0 else 0.0)
            return self._ack(cmd, ok)
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            what = int(p[0])
            if what == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._ack(cmd, ok)
                return self._send_version()
            if what == mav.MAVLINK_MSG_ID_HOME_POSITION:
                self._ack(cmd, ok)
                return self._send_home()
            return self._ack(cmd, unsupported)
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, ok)
            return self._send_version()
        return self._ack(cmd, unsupported)

    def _on_set_position_target_local_ned(self, msg) -> None:
        with self._lock:
            self.last_setpoint_s = self.sim_time_s
            self.offboard_setpoint = np.array([msg.x, msg.y, msg.z, msg.yaw])

    def _on_param_request_read(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        names = list(self.params)
        if msg.param_index >= 0 and not name:
            name = names[msg.param_index] if msg.param_index < len(names) else ""
        if name in self.params:
            self.conn.mav.param_value_send(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                           len(names), names.index(name))

    def _on_param_set(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        names = list(self.params)
        if name in self.params:
            self.params[name] = float(msg.param_value)
            self.conn.mav.param_value_send(name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                           len(names), names.index(name))

    def _on_vision_position_estimate(self, msg) -> None:
        self.mocap = (self.sim_time_s, np.array([msg.x, msg.y, msg.z, msg.yaw]))

    def _on_odometry(self, msg) -> None:
        self.mocap = (self.sim_time_s, np.array([msg.x, msg.y, msg.z, 0.0]))
