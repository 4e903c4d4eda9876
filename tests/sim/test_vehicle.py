"""The real MAVSDK (v4, native) flying the simulated vehicle over loopback UDP."""

import asyncio
import math
import socket

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from flynerf.sim.vehicle import SimVehicle, VehicleConfig
from flynerf.shared.geodesy import ned_to_global


def udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def until(agen, pred, timeout_s: float, what: str):
    async def scan():
        async for x in agen:
            if pred(x):
                return x

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise AssertionError(f"timed out waiting for {what}") from None


def fly(body, cfg: VehicleConfig = VehicleConfig(), timeout_s: float = 60.0):
    """Run ``body(vehicle, action, telemetry, offboard)`` against a fresh vehicle."""

    async def main():
        port = udp_port()
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            with SimVehicle(port, cfg) as v:
                system = await m.first_autopilot(timeout_s=10.0)
                assert system is not None, "MAVSDK did not discover the vehicle"
                tel = TelemetryAsync(system)
                await until(tel.subscribe_health_all_ok(), bool, 10, "health")
                await body(v, ActionAsync(system), tel, OffboardAsync(system))

    asyncio.run(asyncio.wait_for(main(), timeout_s))


def test_arm_takeoff_goto_land():
    async def body(v, act, tel, off):
        await act.set_takeoff_altitude(4.0)
        await act.arm()
        await act.takeoff()
        await until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.9, 20, "takeoff altitude")
        c = v.cfg
        lat, lon, alt = ned_to_global(6.0, -3.0, -5.0, c.home_lat_deg, c.home_lon_deg, c.home_alt_m)
        await act.goto_location(lat, lon, alt, 90.0)
        pv = await until(tel.subscribe_position_velocity_ned(),
                         lambda p: math.dist((p.position.north_m, p.position.east_m, p.position.down_m), (6, -3, -5)) < 0.2,
                         20, "the goto point")
        assert abs(pv.position.down_m + 5) < 0.2
        await act.land()
        await until(tel.subscribe_armed(), lambda a: not a, 30, "landing and disarm")
        pos, _ = v.true_pose_ned()
        assert abs(pos[2]) < 1e-6

    fly(body)


def test_offboard_needs_a_setpoint_then_flies_it():
    async def body(v, act, tel, off):
        await act.arm()
        await act.takeoff()
        await until(tel.subscribe_in_air(), bool, 10, "in air")
        with pytest.raises(OffboardError):
            await off.start()  # no setpoint yet: refused, as PX4 does
        await off.set_position_ned(PositionNedYaw(2.0, 1.0, -3.0, 45.0))
        await off.start()
        await until(tel.subscribe_position_velocity_ned(),
                    lambda p: math.dist((p.position.north_m, p.position.east_m, p.position.down_m), (2, 1, -3)) < 0.15,
                    20, "the offboard setpoint")
        await off.stop()
        await act.land()

    fly(body)


def test_refusals_are_clear_errors():
    async def body(v, act, tel, off):
        with pytest.raises(ActionError):
            await act.takeoff()  # disarmed

    fly(body)
    outside = VehicleConfig(geofence_ned_min=(1.0, 1.0, -10.0), geofence_ned_max=(5.0, 5.0, 1.0))

    async def arm_outside(v, act, tel, off):
        with pytest.raises(ActionError):
            await act.arm()

    fly(arm_outside, outside)


def test_an_approach_ends_on_the_target_itself_and_stays_there():
    # the point mass used to circle its target a few millimetres off, so where a photo caught
    # it depended on the moment; now the last step lands on it (without wind)
    v = SimVehicle(udp_port(), VehicleConfig())
    try:
        s = v.s
        s.armed, s.landed, s.mode = True, False, "HOLD"
        s.pos, s.target = np.array([0.0, 0.0, -5.0]), np.array([3.0, -2.0, -6.5])
        dt = 1.0 / v.cfg.rate_hz
        for _ in range(int(10 / dt)):
            v._physics(dt)
        assert np.array_equal(s.pos, s.target) and not s.vel.any()
        for _ in range(50):
            v._physics(dt)
        assert np.array_equal(s.pos, s.target)
    finally:
        v.stop()
    windy = SimVehicle(udp_port(), VehicleConfig(wind_mps=(0.5, 0.0, 0.0)))
    try:
        s = windy.s
        s.armed, s.landed, s.mode = True, False, "HOLD"
        s.pos, s.target = np.array([0.0, 0.0, -5.0]), np.array([3.0, -2.0, -6.5])
        for _ in range(500):
            windy._physics(dt)
        assert not np.array_equal(s.pos, s.target)  # wind: no snapping onto the target
    finally:
        windy.stop()


def test_the_battery_drains_with_flight_time_and_distance_by_the_energy_model():
    from flynerf.shared.energy import EnergyModel

    e = EnergyModel()
    v = SimVehicle(udp_port(), VehicleConfig(battery_s=e.full_s, battery_s_per_m=e.s_per_m, battery_start=0.9))
    s = v.s
    assert s.battery == 0.9
    s.armed, s.landed, s.mode = True, False, "HOLD"
    s.pos = np.array([0.0, 0.0, -5.0])
    s.target, s.target_yaw = s.pos.copy(), 0.0
    for _ in range(500):  # 10 s of hover
        v._physics(0.02)
    hover = 0.9 - s.battery
    assert hover == pytest.approx(e.pct(10.0, 0.0) / 100, rel=1e-6)
    start, before = s.pos.copy(), s.battery
    s.target = np.array([200.0, 0.0, -5.0])
    for _ in range(500):  # 10 s of flight
        v._physics(0.02)
    moved = float(np.linalg.norm(s.pos - start))
    assert moved > 30 and (before - s.battery) == pytest.approx(e.pct(10.0, moved) / 100, rel=1e-3)
