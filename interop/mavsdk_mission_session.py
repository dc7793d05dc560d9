"""A MAVSDK 4.1 user's mission with the robot, run in the tool environment.

``python mavsdk_mission_session.py udpout://127.0.0.1:PORT`` reads home, uploads a
triangle of waypoints placed about it with the mission plugin, downloads it, arms,
starts it (``start_mission``: PX4's AUTO.MISSION) and waits for it to finish, printing
one JSON object per step on stdout for the checker. MAVSDK is the only import besides
the standard library.
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

#: The legs north and east of home (m), and their speed (m/s).
LEGS = ((0.5, 0.0), (0.5, 0.5))
SPEED = 0.4
EARTH_RADIUS_M = 6378137.0


def emit(step: str, **data: Any) -> None:
    print(json.dumps({"step": step, **data}), flush=True)


def item(lat: float, lon: float) -> MissionItem:
    return MissionItem(
        latitude_deg=lat,
        longitude_deg=lon,
        relative_altitude_m=0.0,
        speed_m_s=SPEED,
        is_fly_through=False,
        gimbal_pitch_deg=math.nan,
        gimbal_yaw_deg=math.nan,
        camera_action=MissionItem.CameraAction.NONE,
        loiter_time_s=math.nan,
        camera_photo_interval_s=math.nan,
        acceptance_radius_m=0.08,
        yaw_deg=math.nan,
        camera_photo_distance_m=math.nan,
        vehicle_action=MissionItem.VehicleAction.NONE,
    )


async def session(url: str) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        if system is None:
            emit("connect", ok=False)
            return
        emit("connect", ok=True)
        tel, action, mission = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        await asyncio.sleep(2.0)
        home = await tel.home()
        emit("home", lat=home.latitude_deg, lon=home.longitude_deg)
        per_deg = EARTH_RADIUS_M * math.pi / 180.0
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        points = [
            (lat0 + n / per_deg, lon0 + e / (per_deg * math.cos(math.radians(lat0))))
            for n, e in LEGS
        ]
        await mission.upload_mission(MissionPlan([item(lat, lon) for lat, lon in points]))
        emit("upload", ok=True)
        back = await mission.download_mission()
        emit(
            "download",
            points=[[i.latitude_deg, i.longitude_deg] for i in back.mission_items],
            sent=points,
        )
        await action.arm()
        await asyncio.sleep(4.0)  # the start-up hold, then balance
        await mission.start_mission()
        emit("start", mode=(await tel.flight_mode()).name)
        finished = False
        for _ in range(900):  # 90 s
            if await mission.is_mission_finished():
                finished = True
                break
            await asyncio.sleep(0.1)
        progress = await mission.mission_progress()
        emit("finished", ok=finished, current=progress.current, total=progress.total)
        await action.disarm()


if __name__ == "__main__":
    asyncio.run(session(sys.argv[1]))
