"""results/lander_paths.py: the flight paths and entry rates of lander agents, on Table 1's episodes."""

import importlib.util

import numpy as np
from conftest import REPO, make_agent

from envs import experiments


def test_flight_paths_are_table1s_episodes(tmp_path):
    spec = importlib.util.spec_from_file_location("lander_paths", REPO / "results" / "lander_paths.py")
    paths = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(paths)
    folder = tmp_path / "lander" / "rlzoo"
    folder.mkdir(parents=True)
    for condition, mode in (("none", "none"), ("comm", "comm")):
        make_agent("lander", mode, 1, folder / f"{condition}_seed1.pt", **experiments.hyperparameters("rlzoo", "lander"))
    # each episode's path starts where the lander does and ends where the episode did: in the zone if it entered
    flights = paths.flights(folder / "comm_seed1.pt", 8, wrong=True)
    recorded = experiments.evaluate_agent(
        "lander", folder / "comm_seed1.pt", "test", 8, tmp_path / "e.json", wrong_message=True
    )
    assert [zone for zone, _, _ in flights] == [e["intent"] for e in recorded["episodes"]]
    assert [entered for _, _, entered in flights] == [bool(e.get("entered_zone")) for e in recorded["episodes"]]
    for (zone, xy, entered), episode in zip(flights, recorded["episodes"]):
        assert len(xy) == episode["length"] + 1 and abs(xy[0, 1] - 1.4) < 0.1
        if entered:
            x0, x1, y0, y1 = paths.ZONES[zone]
            assert x0 <= xy[-1, 0] <= x1 and y0 <= xy[-1, 1] <= y1
    out = tmp_path / "paths"
    args = paths.Args(agents_dir=str(tmp_path), episodes=8, drawn=1, out=str(out))
    paths.main(args)
    text = out.with_suffix(".md").read_text()
    assert out.with_suffix(".png").stat().st_size > 10_000
    none = experiments.evaluate_agent("lander", folder / "none_seed1.pt", "test", 8, tmp_path / "n.json")["episodes"]
    left = np.mean([e["entered_zone"] for e in none if e["intent"] == "left"])
    band_x = [
        xy[(xy[:, 1] >= 0.3) & (xy[:, 1] <= 1.0), 0].mean()
        for zone, xy, _ in paths.flights(folder / "none_seed1.pt", 8, wrong=False)
        if zone == "left" and ((xy[:, 1] >= 0.3) & (xy[:, 1] <= 1.0)).any()
    ]
    assert f"| w/o comm (`none`) | 1 | {left:.2f}, {np.mean(band_x):+.2f} ({np.std(band_x):.2f}) |" in text
    assert "| oracle" not in text  # no oracle agents: its row is left out, not made up
