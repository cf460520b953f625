"""A batch on a Dask cluster secured with TLS (README, "Running a batch on a cluster").

Dask's ``Security.temporary()`` makes a throw-away certificate authority and credentials; the
cluster (scheduler and workers, on loopback) accepts only TLS connections that present them.
"""

import pytest

from primo.analysis.batch import run as batch_run
from primo.analysis.batch.suite import BatchCase, BatchSuite
from primo.diagrams.cli import main

distributed = pytest.importorskip("distributed")
pytest.importorskip("cryptography")

SUITE = BatchSuite(
    name="tls", cases=[BatchCase(id="lwr", scenario="lwr_joint_motion", duration=0.2)]
)


@pytest.fixture(scope="module")
def tls_cluster():
    """A 1-worker LocalCluster that speaks only TLS, and its temporary credentials."""
    from distributed.security import Security

    from primo.analysis.parallel import local_cluster

    security = Security.temporary()
    with local_cluster(1, security=security) as cluster:
        yield cluster, security


def test_a_tls_cluster_runs_a_batch_for_a_client_with_the_credentials(tls_cluster, tmp_path):
    """tls:// on 127.0.0.1; a client with the credentials runs the case (same metrics as local)."""
    cluster, security = tls_cluster
    address = cluster.scheduler_address
    assert address.startswith("tls://127.0.0.1:")
    with distributed.Client(address, security=security) as client:
        rows = batch_run.RunBatch(SUITE, tmp_path / "tls", scheduler=client)
    local = batch_run.RunBatch(SUITE, tmp_path / "local")
    assert [r["status"] for r in rows] == ["ok"]
    assert rows[0]["metrics"] == local[0]["metrics"]


def test_a_client_without_credentials_is_refused(tls_cluster):
    """No certificate: the evaluator cannot connect and says so (SchedulerUnreachableError)."""
    from primo.analysis.parallel import DaskEvaluator, SchedulerUnreachableError

    cluster, _ = tls_cluster
    with pytest.raises(SchedulerUnreachableError, match="cannot be used"):
        DaskEvaluator(cluster.scheduler_address, connect_timeout=3.0)


def test_the_cli_takes_the_credentials_from_dask_config(tls_cluster, tmp_path):
    """`primo batch run --scheduler tls://…` with the credentials in Dask's configuration.

    The README's set-up: ``distributed.comm.tls.ca-file`` and ``client.cert`` / ``client.key``
    (files, or here the PEM texts Security.temporary() holds) in ~/.config/dask or
    ``DASK_DISTRIBUTED__COMM__TLS__...`` variables; the client's Security() reads them.
    """
    import dask

    cluster, security = tls_cluster
    config = {
        "distributed.comm.require-encryption": True,
        "distributed.comm.tls.ca-file": security.tls_ca_file,
        "distributed.comm.tls.client.cert": security.tls_client_cert,
        "distributed.comm.tls.client.key": security.tls_client_key,
    }
    suite = tmp_path / "tls.yaml"
    suite.write_text("name: tls\ncases:\n- {id: lwr, scenario: lwr_joint_motion, duration: 0.2}\n")
    out = tmp_path / "cli"
    with dask.config.set(config):
        code = main(
            ["batch", "run", str(suite), "--scheduler", cluster.scheduler_address,
             "--out", str(out), "--no-progress"]
        )  # fmt: skip
    assert code == 0
    assert [r["status"] for r in batch_run.read_rows(out)] == ["ok"]
