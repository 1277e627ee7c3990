"""The same campaign on a real local Dask cluster (a scheduler and two worker processes on 127.0.0.1) gives the
local run's results trial by trial."""

import json

import pytest

from tests.test_campaign import campaign_file

distributed = pytest.importorskip("distributed")


def test_a_campaign_on_a_local_dask_cluster_equals_the_local_run_trial_by_trial(tmp_path):
    from idse.campaign.runner import run_campaign
    from idse.campaign.spec import expand_trials, load_campaign
    from idse.campaign.trial import run_trial

    path = campaign_file(tmp_path, name="dask", levels=(0.0, 2.0), trials=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=":0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        result = run_campaign(path, tmp_path / "out", scheduler=cluster.scheduler_address, progress=False)
        workers = set(cluster.scheduler.workers)
    assert result["ran"] == 4 and len(workers) == 2
    spec, scenario = load_campaign(path)
    for trial in expand_trials(spec, scenario):
        remote = json.loads((tmp_path / "out" / "trials" / f"{trial['id']}.json").read_text())
        local = run_trial(trial)
        assert remote["seed"] == local["seed"]
        for key, value in local["metrics"].items():
            if not key.startswith("controller_step_time"):  # wall-clock figures differ run to run
                assert remote["metrics"][key] == value, (trial["id"], key)
