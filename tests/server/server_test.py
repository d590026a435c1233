#!/usr/bin/python3
"""End-to-end tests of granflow-server with the real client on loopback.

    server_test.py SCENARIO --server BIN --client BIN --workdir DIR

Each scenario starts its own server (port 0, its own data directory under
DIR/SCENARIO), drives it with the `granflow` client as a user's script would
(exit codes and output), and checks the result files with h5py. The
scenarios live by concern in scenarios_jobs.py, scenarios_studies.py,
scenarios_identity.py and scenarios_faults.py, what they share in
harness.py (which tests/slurm/slurm_test.py uses too).
"""

import argparse
import sys

import scenarios_faults
import scenarios_identity
import scenarios_jobs
import scenarios_studies
from harness import Test, run_scenario

SCENARIOS = {f.__name__: f for module in (scenarios_jobs, scenarios_studies, scenarios_identity,
                                          scenarios_faults)
             for f in module.SCENARIOS}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("scenario", choices=sorted(SCENARIOS))
    p.add_argument("--server", required=True)
    p.add_argument("--client", required=True)
    p.add_argument("--workdir", required=True)
    p.add_argument("--fault-inject", help="fault_inject.so, for journal_full")
    p.add_argument("--hostile-client", help="hostile_client, for hostile")
    p.add_argument("--watch-swarm", help="watch_swarm, for thousand_watchers")
    args = p.parse_args()
    return run_scenario(SCENARIOS[args.scenario], Test(args))


if __name__ == "__main__":
    sys.exit(main())
