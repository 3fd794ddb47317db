"""Make docs/img/rerun-case-2-3.png: a vehicle-level run of the paper's case 2-3 recorded
and rendered by rerun's headless viewer.

Needs Debian's Vulkan software rasterizer: ``apt-get install -y mesa-vulkan-drivers
libvulkan1``. The headless viewer listens on a local gRPC port (9911 here) while it runs;
the viewer's analytics settings go to a temporary XDG folder. Run from the repository root:
``python docs/img/rerun_screenshot.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from swarmsim.recording import record_run
from swarmsim.recording.directory import levels_from_trajectories
from swarmsim.scenario.builtin import resolve_scenario
from swarmsim.scenario.loader import load_scenario
from swarmsim.vehicles import VehicleConfig, simulate_vehicles

OUT = Path(__file__).with_name("rerun-case-2-3.png")
STEPS = 300
SHOW_AT = 156.0  # seconds of sim_time: just after the disturbance at step 150


def main() -> int:
    sc = load_scenario(resolve_scenario("paper/case-2-3"))
    cfg = VehicleConfig.from_table(
        {
            "mode": "physical",
            "fleet": 30,
            "breakdowns": {"mtbf": 150, "mttr": 10},
            "position_interval": 0.25,
        },
        source="screenshot",
        factory=sc.factory,
    )
    res = simulate_vehicles(sc, 1, steps=STEPS, config=cfg)
    tabs = res.tables()
    tmp = Path(tempfile.mkdtemp(prefix="swarmsim-shot-"))
    rrd = record_run(
        tmp / "case-2-3-vehicles.rrd",
        factory=sc.factory,
        levels=levels_from_trajectories(tabs["trajectories"], 0, "trajectories"),
        steps=STEPS,
        routes_frame=tabs["routes"],
        segments_frame=tabs["segments"],
        trips_frame=tabs["trips"],
        events_frame=tabs["events"],
        name="case-2-3, vehicle level (physical, 30 vehicles)",
    )
    os.environ.setdefault("XDG_CONFIG_HOME", str(tmp / "config"))
    os.environ.setdefault("XDG_DATA_HOME", str(tmp / "data"))
    from rerun.experimental import ViewerClient

    viewer = ViewerClient.spawn(headless=True, port=9911, hide_welcome_screen=True)
    try:
        viewer.open(str(rrd.resolve()))
        time.sleep(3)  # let the recording load
        viewer.set_time("sim_time", duration=SHOW_AT, play_state="paused")
        time.sleep(3)
        viewer.save_screenshot(str(OUT.resolve()))
    finally:
        viewer.quit()
    print(f"wrote {OUT} from {rrd}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
