"""A new MAVSDK 4.1 user's session with the robot, run in the tool environment.

``python mavsdk_session.py udpout://127.0.0.1:PORT`` connects, reads attitude and the
version, lists and sets parameters, arms, drives with manual control, disarms, and
prints one JSON object per step on stdout, for the checker to compare with the
robot's own log. MAVSDK is the only import besides the standard library.
"""

from __future__ import annotations

import asyncio
import json
import sys
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

SET_NAME, SET_VALUE = "KF_R", 0.25


def emit(step: str, **data: Any) -> None:
    print(json.dumps({"step": step, **data}), flush=True)


async def wait_mode(tel: TelemetryAsync, name: str, timeout: float) -> str:
    end = asyncio.get_running_loop().time() + timeout
    mode = ""
    while asyncio.get_running_loop().time() < end:
        mode = (await tel.flight_mode()).name
        if mode == name:
            break
        await asyncio.sleep(0.1)
    return mode


async def stick(manual: ManualControlAsync, x: float, seconds: float) -> None:
    # MAVSDK wants a stream of inputs (10 Hz or more) before and during manual control.
    for _ in range(round(seconds / 0.05)):
        await manual.set_manual_control_input(x, 0.0, 0.5, 0.0)
        await asyncio.sleep(0.05)


async def session(url: str) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        if system is None:
            emit("connect", ok=False)
            return
        emit(
            "connect",
            ok=True,
            autopilot=str(await system.autopilot_type()),
            vehicle=str(await system.vehicle_type()),
        )
        tel, info = TelemetryAsync(system), InfoAsync(system)
        par, action = ParamAsync(system), ActionAsync(system)
        manual = ManualControlAsync(system)
        modes: list[str] = []

        async def watch() -> None:
            async for mode in tel.subscribe_flight_mode():
                if not modes or modes[-1] != mode.name:
                    modes.append(mode.name)

        watcher = asyncio.create_task(watch())
        await asyncio.sleep(2.0)  # what MAVSDK asks at connect, and its answers
        v = await info.get_version()
        emit(
            "version",
            major=v.flight_sw_major,
            minor=v.flight_sw_minor,
            patch=v.flight_sw_patch,
            type=str(v.flight_sw_version_type),
        )
        att = await tel.attitude_euler()
        emit(
            "attitude",
            pitch_deg=att.pitch_deg,
            roll_deg=att.roll_deg,
            timestamp_us=att.timestamp_us,
        )
        home = await tel.home()
        emit("home", north=home.local_north_m, east=home.local_east_m, down=home.local_down_m)
        emit("landed", state=(await tel.landed_state()).name)
        params = await par.get_all_params()
        emit(
            "params",
            floats={p.name: p.value for p in params.float_params},
            ints={p.name: p.value for p in params.int_params},
        )
        await par.set_param_float(SET_NAME, SET_VALUE)
        emit("set", name=SET_NAME, value=await par.get_param_float(SET_NAME))
        emit("mode_before_arm", mode=(await tel.flight_mode()).name)
        await action.arm()
        mode = await wait_mode(tel, "HOLD", 15.0)
        emit("arm", armed=await tel.armed(), mode=mode)
        await stick(manual, 0.5, 1.0)
        await manual.start_position_control()
        await stick(manual, 0.5, 2.5)
        mode = (await tel.flight_mode()).name
        await stick(manual, 0.0, 0.5)
        emit("manual", mode=mode)
        await action.disarm()
        await asyncio.sleep(1.5)
        emit("disarm", armed=await tel.armed(), mode=(await tel.flight_mode()).name)
        watcher.cancel()
        emit("modes", seen=modes)


if __name__ == "__main__":
    asyncio.run(session(sys.argv[1]))
