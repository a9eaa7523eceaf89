"""A comparison spec's bad input names the file and the ``comparison.`` field (``comparison.dof:
[0]`` once said ``<dict>: robot.dof``, ``snn_train_targets: [0]`` ``<dict>: schedule[0].targets``)."""

from __future__ import annotations

import pytest
from tiny import run_cli, tiny_spec, write_spec

from dreach.agents.rl_compare import load_comparison
from dreach.exceptions import SpecError


@pytest.mark.parametrize(("robot", "comparison", "pattern"), [
    (None, {"dof": [0]}, r"comparison.dof\[0\]: Input should be greater than or equal to 1 \(got 0\)"),
    (None, {"dof": [1], "snn_train_targets": [0]},
     r"comparison.snn_train_targets\[0\]: Input should be greater than 0 \(got 0\)"),
    ({"kind": "urdf", "name": "panda", "dof": 1}, {"dof": [1, 8]},
     r"comparison.dof\[1\]: 8: robot: dof 8 is out of range for panda; allowed: 1-7"),
])
def test_comparison_errors_name_the_file_and_the_comparison_field(tmp_path, capsys, robot, comparison, pattern):
    data = tiny_spec(seeds=[0], **({"robot": robot} if robot else {}))
    data["comparison"] = {"agents": [], **comparison}
    path = write_spec(tmp_path / "c.yaml", data)
    with pytest.raises(SpecError, match=rf"^{path}: {pattern}$"):
        load_comparison(path)
    code, _, err = run_cli(capsys, "rl-compare", str(path), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1 and f"{path}: comparison." in err, err
    assert "<dict>" not in err
