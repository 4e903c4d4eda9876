"""The onboard flight layer against the simulated vehicle, through the real MAVSDK."""

import asyncio
import socket

import numpy as np
import pytest

from flynerf.onboard.flight import Flight, FlightConfig, FlightError
from flynerf.shared.geometry import world_from_ned
from flynerf.shared.survey import rectangle_survey
from flynerf.sim.vehicle import SimVehicle, VehicleConfig


def udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(body, vcfg=VehicleConfig(), fcfg_kw=None, timeout_s=120):
    async def main():
        port = udp_port()
        cfg = FlightConfig(address=f"udpin://127.0.0.1:{port}", **(fcfg_kw or {}))
        with SimVehicle(port, vcfg) as v:
            async with Flight(cfg) as f:
                await body(v, f)

    asyncio.run(asyncio.wait_for(main(), timeout_s))


@pytest.mark.parametrize("still_mps", [None, 0.1])
def test_survey_rectangle_waypoints_reached(still_mps):
    # with still_mps the vehicle is caught in its hover: the simulated one then sits on the
    # waypoint itself, so a survey's photos have the same poses in every run
    poses = rectangle_survey((-3, -2), (3, 2), 4.0, (0, 0, 0), margin_m=1.0, n_poses=8)
    reached = []

    async def body(v, f):
        await f.takeoff(4.0)

        async def at(i, pose):
            true_ned, yaw = v.true_pose_ned()
            reached.append((world_from_ned(true_ned), np.degrees(yaw)))

        errors = await f.fly_poses(poses, at, speed_mps=3.0)
        assert max(errors) <= 0.3
        await f.land()

    run(body, fcfg_kw={"still_mps": still_mps})
    assert len(reached) == len(poses)
    for (pos, yaw), pose in zip(reached, poses):
        assert np.linalg.norm(pos - pose.position_m) <= (0.3 if still_mps is None else 1e-4)  # the true position
        assert abs((yaw - pose.yaw_deg + 180) % 360 - 180) <= 6


def test_vehicle_gone_silent_aborts_with_a_clear_error():
    async def body(v, f):
        await f.takeoff(3.0)
        v.silent.set()
        with pytest.raises(FlightError, match="lost link"):
            await f.fly_poses(rectangle_survey((-3, -3), (3, 3), 3.0, (0, 0, 0), n_poses=4))

    run(body, fcfg_kw={"link_timeout_s": 1.0})


def test_refused_takeoff_is_a_clear_error():
    fence = VehicleConfig(geofence_ned_min=(1.0, 1.0, -10.0), geofence_ned_max=(5.0, 5.0, 1.0))

    async def body(v, f):
        with pytest.raises(FlightError, match="arm: refused by the autopilot"):
            await f.takeoff(3.0)

    run(body, fence)


def test_low_battery_ends_the_flight():
    async def body(v, f):
        await f.takeoff(2.0)
        v.s.battery = 0.15
        with pytest.raises(FlightError, match="battery"):
            await f.fly_poses(rectangle_survey((-3, -3), (3, 3), 2.0, (0, 0, 0), n_poses=4))
        await asyncio.sleep(0.5)
        assert v.s.mode in ("RTL", "LAND")

    run(body)


def test_a_vehicle_that_never_holds_still_times_out_saying_so():
    # in wind the simulated vehicle drifts and never sits on its waypoint: with a still limit
    # it cannot take, the waypoint times out with the speed named, not only the distance
    async def body(v, f):
        await f.takeoff(3.0)
        with pytest.raises(FlightError, match=r"not reached within 4 s \(error .* m/s over the still limit 1e-06\)"):
            await f.goto(np.array([1.0, 1.0, 3.0]), 0.0)

    run(body, VehicleConfig(wind_mps=(0.4, 0.0, 0.0)), fcfg_kw={"still_mps": 1e-6, "waypoint_timeout_s": 4.0})


def test_a_short_hop_with_a_half_turn_is_reached():
    # the hop ends long before the half turn does (90 deg/s): the vehicle keeps turning in its
    # hover until it faces the waypoint's heading (it once froze there, and the flight timed out)
    async def body(v, f):
        await f.takeoff(2.0)
        await f.goto(np.array([0.0, 4.0, 2.0]), 180.0)
        await f.goto(np.array([0.75, 4.25, 2.25]), 0.0)
        assert abs((np.degrees(v.true_pose_ned()[1]) + 180) % 360 - 180) <= 5

    run(body, fcfg_kw={"still_mps": 0.1, "waypoint_timeout_s": 10.0})


def test_a_heading_never_reached_times_out_saying_so():
    async def body(v, f):
        await f.takeoff(2.0)
        with pytest.raises(FlightError, match=r"not reached within 3 s \(error 0.\d\d m, heading .* deg, 90.0 off \(tolerance 5\)\)"):
            await f.goto(np.array([0.0, 0.0, 2.0]), 90.0)

    run(body, VehicleConfig(max_yaw_rate_dps=0.0), fcfg_kw={"still_mps": 0.1, "waypoint_timeout_s": 3.0})
