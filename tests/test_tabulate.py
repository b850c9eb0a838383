"""``python -m darcjax.tabulate``: evaluate JSON files -> one Markdown row per run and arena."""

import json

import pytest

from darcjax import evaluate, tabulate


def _summary(arena, per_seed, run=None):
    """An evaluate-style summary: the pooled figures are the seeds' means (equal episodes per seed)."""
    pooled = {k: sum(s[k] for s in per_seed) / len(per_seed) for k in tabulate.FIGURES}
    out = {"arena": arena, "episodes": sum(s["episodes"] for s in per_seed), **pooled, "per_seed": per_seed}
    return {**out, **({"run": run} if run else {})}


def _seed(success, collision, path, spl, episodes=100):
    return {
        "success_rate": success,
        "collision_rate": collision,
        "timeout_rate": round(1 - success - collision, 6),
        "mean_path_length_m": path,
        "spl": spl,
        "episodes": episodes,
    }


@pytest.fixture
def files(tmp_path):
    single = tmp_path / "c3.json"
    single.write_text(
        json.dumps(
            _summary("corridor_3m", [_seed(0.9, 0.1, 12.0, 0.8), _seed(0.7, 0.2, 13.0, 0.6)], "runs/ppo")
        )
    )
    suite = tmp_path / "suite.json"
    sets = {
        "corridor_3m_test": _summary("corridor_3m_test", [_seed(0.5, 0.5, 11.0, 0.45)]),
        "maze": _summary("maze", [_seed(0.0, 0.25, float("nan"), 0.0)]),
    }
    suite.write_text(json.dumps({"suite": "heldout", "run": "x/peemef_darc", "sets": sets}))
    return single, suite


def test_rows_carry_the_seed_mean_and_spread_and_the_papers_path(files, capsys, tmp_path):
    single, suite = files
    out = tmp_path / "t.json"
    assert tabulate.main([str(single), str(suite), "--paper", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| run | arena | seeds |") and lines[0].endswith("paper path (m) |")
    # two seeds at 0.9 and 0.7: mean 0.8, sample std 0.1 * sqrt(2); the paper's PPO on Environment-1: 12.86 m
    assert (
        lines[2] == "| ppo | corridor_3m | 2 | 100 | 0.800 ± 0.141 | 0.150 | 0.050 | 12.50 | 0.700 | 12.86 |"
    )
    assert (
        lines[3]
        == "| peemef_darc | corridor_3m_test | 1 | 100 | 0.500 | 0.500 | 0.000 | 11.00 | 0.450 | 12.93 |"
    )
    # no success: no path length; the paper lists no maze
    assert lines[4] == "| peemef_darc | maze | 1 | 100 | 0.000 | 0.250 | 0.750 | - | 0.000 | - |"
    rows = json.loads(out.read_text())
    assert [(r["run"], r["arena"]) for r in rows] == [
        ("ppo", "corridor_3m"),
        ("peemef_darc", "corridor_3m_test"),
        ("peemef_darc", "maze"),
    ]
    assert rows[0]["success_std"] == pytest.approx(0.1 * 2**0.5) and rows[1]["success_std"] is None


def test_labels_replace_the_run_names_and_a_repeated_arena_is_refused(files, capsys):
    single, suite = files
    assert tabulate.main([str(single), str(suite), "--labels", "a", "b"]) == 0
    text = capsys.readouterr().out
    assert "| a | corridor_3m |" in text and "| b | maze |" in text and "paper" not in text
    with pytest.raises(SystemExit) as e:
        tabulate.main([str(single), str(single)])
    assert e.value.code == 2
    assert "'ppo' has two evaluations on 'corridor_3m'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tabulate.main([str(single), "--labels", "a", "b"])
    assert "2 labels for 1 files" in capsys.readouterr().err


def test_a_file_that_is_not_an_evaluation_is_refused_naming_it(tmp_path, capsys):
    for text in ("{not json", json.dumps({"arena": "open", "success_rate": 1.0}), "[1, 2]"):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(SystemExit) as e:
            tabulate.main([str(bad)])
        assert e.value.code == 2 and f"{bad}: not" in capsys.readouterr().err


def test_the_paper_table_is_the_papers(tmp_path):
    paper = tabulate.load_paper()
    # Table 1 of the paper: Environment-2 lists four algorithms, Environment-1 and -3 six (no DDPG)
    assert paper["peemef_darc"] == {
        "corridor_3m": 12.32,
        "corridor_2m": 13.56,
        "corridor_3m_test": 12.93,
        "corridor_2m_test": 13.24,
    }
    assert sum("corridor_2m" in v for v in paper.values()) == 4
    assert sum("corridor_3m_test" in v for v in paper.values()) == 6
    assert "ddpg" not in paper


def test_an_evaluate_json_round_trips(tiny_finished, tmp_path, capsys):
    out = tmp_path / "e.json"
    assert evaluate.main(["--run", str(tiny_finished), "--episodes", "4", "--json", str(out)]) == 0
    written = json.loads(out.read_text())
    capsys.readouterr()
    assert tabulate.main([str(out)]) == 0
    (row,) = capsys.readouterr().out.strip().splitlines()[2:]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:4] == ["run", "open", "1", "4"]  # the run folder's name; tiny_finished's arena
    assert cells[4] == f"{written['success_rate']:.3f}" and cells[8] == f"{written['spl']:.3f}"
