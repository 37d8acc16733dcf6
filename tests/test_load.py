"""Load and soak, short: the policy server under four client processes at their maximum rate,
and many predictions and fusions in one process (resident memory after warm-up). The compact
checkpoint runs one denoising pass per answer here (``?sampler=ddim&steps=1&consensus=1``):
the same model, codec and fusion code in every call, in seconds instead of minutes; the long
runs and their figures are `sculpt-load-policy` and `sculpt-soak` (README)."""
import pytest

from helpers.cell_graph import CONFIG
from helpers.ros_harness import node_command
from sculpt_eval.soak import soak
from sculpt_policy.load_test import run_load

pytestmark = pytest.mark.fault
FAST = "models/compact?sampler=ddim&steps=1&consensus=1"      # one network pass an answer


@pytest.mark.ros
def test_policy_server_four_clients_no_failed_calls(launch, ros_client, ros_domain):
    _, env = ros_domain
    server = launch(node_command("policy_server", params=CONFIG / "policy_server.yaml",
                                 ros_args=["-p", f"policies:=['compact={FAST}']",
                                           "-p", "default_policy:=compact"]))
    ros_client.wait_for(lambda: "serving" in server.output(), 120, "policy_server up")
    res = run_load(clients=4, seconds=4.0, start_delay=4.0, env=env)
    print(f"\n[load] 4 clients x 4 s, compact: {res['calls']} calls, {res['failures']} failed,"
          f" p50 {res['p50_ms']:.0f} ms, p99 {res['p99_ms']:.0f} ms")
    assert res["failures"] == 0, res["failure_messages"]
    assert res["calls"] >= 20
    assert server.alive()


def test_soak_resident_memory_flat_after_warm_up():
    res = soak(n_predict=60, n_fusions=60, warmup=20, policy=FAST, report=lambda _: None)
    print(f"\n[soak] 60+60 calls: RSS {res['rss_after_warmup_mb']:.1f} -> "
          f"{res['rss_final_mb']:.1f} MB ({res['growth_percent']:+.2f} %)")
    assert res["growth_percent"] < 10.0
