"""swarmsim check refuses the swarm actuator (K > 1) until its checks use the swarm's moments:
with the single actuator's moments it certified a design that violates (46)."""

from __future__ import annotations

from pathlib import Path

from swarmsim.cli.main import main

CASE1 = Path(__file__).resolve().parents[1] / "scenarios" / "paper" / "case-1.toml"


def _swarm_file(tmp_path: Path, vehicles: int) -> Path:
    text = CASE1.read_text().replace("[control]", "[control]\ndead_zone = 1.1111", 1)
    swarm = f'[transport]\nactuator = {{ model = "swarm", vehicles = {vehicles} }}'
    text = text.replace("[transport]", swarm, 1)
    path = tmp_path / "swarm.toml"
    path.write_text(text)
    return path


def test_check_refuses_a_swarm_with_a_clear_error(tmp_path, capsys) -> None:
    status = main(["check", str(_swarm_file(tmp_path, 4)), "--no-montecarlo"])
    err = capsys.readouterr().err
    assert status == 2
    assert "transport.actuator.vehicles = 4" in err and "single actuator" in err


def test_a_swarm_of_one_is_still_checked(tmp_path, capsys) -> None:
    status = main(
        ["check", str(_swarm_file(tmp_path, 1)), "--no-montecarlo", "--random-states", "200"]
    )
    assert status in (0, 1)
    assert "transport.actuator.vehicles" not in capsys.readouterr().err
