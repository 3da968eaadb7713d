"""A sweep on a Dask cluster across hosts, with TLS (issue 21): network namespaces stand
for the hosts.

The test builds the network itself and removes it at the end, whatever happens (the
``tls_cluster`` fixture):

* one namespace per host: ``<tag>-sched`` (the scheduler) and ``<tag>-w1``, ``<tag>-w2``
  (a worker each); the client (this process, the CLI) stays in the root namespace;
* a bridge ``<tag>br`` in the root namespace, and per namespace a veth pair, one end in
  the namespace, the other on the bridge: one Ethernet segment, no routing, no forwarding;
* a /24 of 10.213.X.0 that no interface or route of the machine uses: the bridge .1, the
  scheduler .10, the workers .11 and .12 (addresses that exist only on these links);
* a CA, and certificates signed by it for the scheduler, each worker (their IP address as
  subjectAltName) and the client, made here with ``openssl``; and another CA's client
  certificate (a stranger).

The scheduler and workers are the ``dask`` command's (``ip netns exec NS dask scheduler
--protocol tls --tls-ca-file ... --tls-cert ... --tls-key ...``), this worktree's code on
their PYTHONPATH. The sweep is ``pycontrol sweep FILE --scheduler tls://10.213.X.10:8786``,
the client's TLS settings given through the Dask configuration: once as a YAML file in
``DASK_CONFIG``, once as ``DASK_DISTRIBUTED__COMM__TLS__...`` variables (docs/clusters.md).

The oracle for the results is a local run (``--workers 1``): ``sweep.csv`` byte for byte.
Where ``ip netns`` cannot be used (not root, no iproute2, no network namespaces) the test
fails, naming what is missing: it is not skipped.
"""

import json
import os
import random
import shutil
import signal
import socket
import ssl
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_sweep import BASE, write_sweep

ROOT = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).parent / "dask"
PORT = 8786  # each host is a namespace of its own: no port is taken there
TAG = f"pcs{os.getpid() % 100000:05d}"
HOSTS = {"sched": 10, "w1": 11, "w2": 12}

#: Six cheap points (nominal and MTD on short circles), all files written (the cluster's
#: workers send them back to the client).
DOCUMENT = {**BASE, "sweep": {"grid": {"timing.period": [1.0, 1.5, 2.0], "path.radius": [0.01, 0.02]}}}


def _ip(*args, check=True) -> subprocess.CompletedProcess:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"ip {' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()}")
    return proc


def _require_netns() -> None:
    """Fail (not skip) naming what is missing for ``ip netns``."""
    if shutil.which("ip") is None:
        pytest.fail("the TLS cluster test needs `ip` (iproute2) on PATH to build network namespaces: not found")
    if shutil.which("openssl") is None:
        pytest.fail("the TLS cluster test needs `openssl` on PATH to make its CA and certificates: not found")
    if os.geteuid() != 0:
        pytest.fail(f"the TLS cluster test needs root (CAP_NET_ADMIN) for `ip netns add`; running as uid {os.geteuid()}")
    probe = f"{TAG}-probe"
    proc = _ip("netns", "add", probe, check=False)
    if proc.returncode != 0:
        pytest.fail(f"the TLS cluster test needs network namespaces: `ip netns add {probe}` failed: {proc.stderr.strip()}")
    _ip("netns", "del", probe, check=False)
    proc = _ip("link", "add", f"{TAG}pb", "type", "bridge", check=False)
    if proc.returncode != 0:
        pytest.fail(f"the TLS cluster test needs a Linux bridge: `ip link add {TAG}pb type bridge` failed: "
                    f"{proc.stderr.strip()}")
    _ip("link", "del", f"{TAG}pb", check=False)


def _free_subnet() -> str:
    """``10.213.X`` that no address or route of this machine uses."""
    used = _ip("-4", "addr").stdout + _ip("-4", "route", "show", "table", "all").stdout
    free = [x for x in range(1, 255) if f"10.213.{x}." not in used]
    assert free, "no free 10.213.X.0/24 for the test's links"
    return f"10.213.{random.Random(os.getpid()).choice(free)}"


def _openssl(*args, cwd: Path) -> None:
    proc = subprocess.run(["openssl", *map(str, args)], cwd=cwd, capture_output=True, text=True)
    assert proc.returncode == 0, f"openssl {' '.join(map(str, args))}: {proc.stderr}"


def make_ca(folder: Path, name: str) -> None:
    """``name.pem`` and ``name.key``: a self-signed CA (EC P-256, valid 2 days)."""
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2", "-subj", f"/CN=pycontrol test {name}",
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
             cwd=folder)


def make_cert(folder: Path, name: str, ca: str, ip: str | None = None) -> tuple[Path, Path]:
    """``name.pem`` and ``name.key`` signed by the CA ``ca``; for TLS servers and clients
    alike (Dask's nodes are both), the IP address as subjectAltName."""
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key",
             "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=folder)
    (folder / f"{name}.ext").write_text("basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                                        "extendedKeyUsage=serverAuth,clientAuth\n"
                                        + (f"subjectAltName=IP:{ip}\n" if ip else ""))
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
             "-days", "2", "-out", f"{name}.pem", "-extfile", f"{name}.ext", cwd=folder)
    return folder / f"{name}.pem", folder / f"{name}.key"


def _wait_for(condition, *, timeout: float, what: str, poll: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _environment(**extra) -> dict:
    """This process's environment with this worktree's code first on PYTHONPATH, no Dask
    settings of its own (each process is given its own), plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env.update(extra)
    return env


class Network:
    """The namespaces, bridge and veth pairs; :meth:`remove` takes all of it down."""

    def __init__(self):
        self.namespaces, self.bridge, self.subnet = [], None, None

    def build(self) -> dict:
        self.subnet = _free_subnet()
        self.bridge = f"{TAG}br"
        _ip("link", "add", self.bridge, "type", "bridge")
        _ip("addr", "add", f"{self.subnet}.1/24", "dev", self.bridge)
        _ip("link", "set", self.bridge, "up")
        addresses = {}
        for i, (host, last) in enumerate(HOSTS.items()):
            ns, outside, inside = f"{TAG}-{host}", f"{TAG}h{i}", f"{TAG}n{i}"
            _ip("netns", "add", ns)
            self.namespaces.append(ns)
            _ip("link", "add", outside, "type", "veth", "peer", "name", inside)
            _ip("link", "set", inside, "netns", ns)
            _ip("link", "set", outside, "master", self.bridge)
            _ip("link", "set", outside, "up")
            _ip("-n", ns, "addr", "add", f"{self.subnet}.{last}/24", "dev", inside)
            _ip("-n", ns, "link", "set", inside, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            addresses[host] = f"{self.subnet}.{last}"
        return addresses

    def remove(self) -> list[str]:
        """Kill what still runs in the namespaces, delete them (their veth ends go with
        them, and the peers on the bridge) and the bridge; returns what is left."""
        for ns in self.namespaces:
            for pid in _ip("netns", "pids", ns, check=False).stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
        for i in range(len(HOSTS)):  # a veth pair goes with either end; the namespace's goes late
            _ip("link", "del", f"{TAG}h{i}", check=False)
        for ns in self.namespaces:
            _ip("netns", "del", ns, check=False)
        if self.bridge:
            _ip("link", "del", self.bridge, check=False)

        def left():
            names = [ns for ns in self.namespaces if ns in _ip("netns", "list", check=False).stdout.split()]
            links = [line.split(":")[1].strip().split("@")[0]
                     for line in _ip("-o", "link", check=False).stdout.splitlines()]
            return names + [name for name in links if name.startswith(TAG)]

        deadline = time.monotonic() + 10  # the kernel removes a namespace's devices asynchronously
        while left() and time.monotonic() < deadline:
            time.sleep(0.1)
        return left()


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    """The network, the certificates, a TLS scheduler and two workers (no nanny: a killed
    worker stays dead) in their namespaces. Yields a dict: ``address`` (tls://...),
    ``certs`` (folder), ``workers`` (name -> process), ``scheduler`` (the process), ``log``."""
    _require_netns()
    folder = tmp_path_factory.mktemp("tls-cluster")
    network, processes = Network(), []
    log = open(folder / "dask.log", "w")
    try:
        addresses = network.build()
        certs = folder / "certs"
        certs.mkdir()
        make_ca(certs, "ca")
        for host, ip in addresses.items():
            make_cert(certs, host, "ca", ip)
        make_cert(certs, "client", "ca")
        make_ca(certs, "other-ca")
        make_cert(certs, "stranger", "other-ca")

        def start(host, *args):
            tls = ["--tls-ca-file", certs / "ca.pem", "--tls-cert", certs / f"{host}.pem", "--tls-key",
                   certs / f"{host}.key"]
            proc = subprocess.Popen(["ip", "netns", "exec", f"{TAG}-{host}", DASK, *map(str, args), *map(str, tls)],
                                    env=_environment(), stdout=log, stderr=log, start_new_session=True)
            processes.append(proc)
            return proc

        address = f"tls://{addresses['sched']}:{PORT}"
        scheduler_file = folder / "scheduler.json"
        scheduler = start("sched", "scheduler", "--protocol", "tls", "--host", addresses["sched"], "--port", PORT,
                          "--no-dashboard", "--scheduler-file", scheduler_file)
        _wait_for(lambda: scheduler_file.exists() and json.loads(scheduler_file.read_text() or "{}").get("address"),
                  timeout=60, what="the TLS scheduler")
        assert json.loads(scheduler_file.read_text())["address"] == address
        workers = {host: start(host, "worker", address, "--name", host, "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--host", addresses[host])
                   for host in ("w1", "w2")}
        yield {"address": address, "certs": certs, "workers": workers, "scheduler": scheduler, "log": folder / "dask.log",
               "addresses": addresses}
    finally:
        for proc in processes:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        left = network.remove()
        log.close()
        assert not left, f"left behind: {left}"


def client_security(certs: Path):
    from distributed.security import Security

    return Security(tls_ca_file=str(certs / "ca.pem"), tls_client_cert=str(certs / "client.pem"),
                    tls_client_key=str(certs / "client.key"), require_encryption=True)


def tls_environment(certs: Path, **extra) -> dict:
    """The client's TLS settings as Dask configuration variables."""
    return _environment(DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION="True",
                        DASK_DISTRIBUTED__COMM__TLS__CA_FILE=str(certs / "ca.pem"),
                        DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT=str(certs / "client.pem"),
                        DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY=str(certs / "client.key"), **extra)


def sweep_cli(path, out, *args, env, timeout=600):
    return subprocess.run([sys.executable, "-m", "pycontrol", "sweep", str(path), "--out", str(out), *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=timeout)


def _host_port(address: str) -> tuple[str, int]:
    host, port = address.removeprefix("tls://").rsplit(":", 1)
    return host, int(port)


def _tls_refusal(address: str, context: ssl.SSLContext) -> str:
    """What the scheduler answers a TLS client of ``context``: the error its handshake
    ends in ("" when it is let in). TLS 1.2 (Dask's minimum): there the server asks for
    the client's certificate and checks it within the handshake, so a refusal is an alert
    the handshake itself ends with (in TLS 1.3 the client's side of the handshake is over
    first, and the alert races the first read: an alert or a bare EOF)."""
    context.maximum_version = ssl.TLSVersion.TLSv1_2
    with socket.create_connection(_host_port(address), timeout=10) as raw:
        try:
            with context.wrap_socket(raw):
                return ""
        except (ssl.SSLError, ConnectionError) as exc:
            return str(exc)


def test_the_tls_cluster_refuses_clients_without_a_certificate_and_plain_tcp(tls_cluster, tmp_path, fmu_path):
    address, certs = tls_cluster["address"], tls_cluster["certs"]
    path = write_sweep(tmp_path / "speeds.toml", DOCUMENT)
    # the CLI without a client certificate (the CA alone): refused before it connects, saying what to set
    env = _environment(DASK_DISTRIBUTED__COMM__TLS__CA_FILE=str(certs / "ca.pem"))
    proc = sweep_cli(path, tmp_path / "no-cert", "--scheduler", address, "--no-cache", "--fmu", fmu_path, env=env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert f"--scheduler {address}: no client certificate configured; a TLS scheduler admits only clients with a " \
           "certificate of its CA" in proc.stderr and "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT" in proc.stderr
    # and the scheduler itself: a TLS client without a certificate, or with another CA's, is refused
    anonymous = ssl.create_default_context(cafile=str(certs / "ca.pem"))
    anonymous.check_hostname = False
    refusal = _tls_refusal(address, anonymous).lower()
    assert "handshake failure" in refusal or "certificate required" in refusal, refusal
    stranger = ssl.create_default_context(cafile=str(certs / "ca.pem"))
    stranger.check_hostname = False
    stranger.load_cert_chain(certs / "stranger.pem", certs / "stranger.key")
    refusal = _tls_refusal(address, stranger).lower()
    assert "unknown ca" in refusal, refusal
    member = ssl.create_default_context(cafile=str(certs / "ca.pem"))
    member.check_hostname = False
    member.load_cert_chain(certs / "client.pem", certs / "client.key")
    assert _tls_refusal(address, member) == ""  # the probe itself: a certificate of the CA is let in
    # a plain tcp:// connection to the TLS port: refused, and the message says it is a TLS port
    plain = "tcp://" + address.removeprefix("tls://")
    proc = sweep_cli(path, tmp_path / "plain", "--scheduler", plain, "--no-cache", "--fmu", fmu_path,
                     env=_environment(DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="5s"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert f"cannot connect to the Dask scheduler at {plain}" in proc.stderr, proc.stderr[-3000:]
    assert "that port speaks TLS: the scheduler refuses plain tcp:// connections; use " \
           f"{address}" in proc.stderr, proc.stderr[-3000:]
    assert not (tmp_path / "no-cert" / "points").exists() and not (tmp_path / "plain" / "points").exists()
    # nobody got in: the scheduler saw no client but this test's own, which has the certificate
    from distributed import Client

    with Client(address, security=client_security(certs), timeout="30s") as client:
        clients = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.clients))
        assert len([c for c in clients if c != "fire-and-forget"]) == 1, clients


def test_a_sweep_over_tls_equals_the_local_run_even_when_a_worker_is_killed(tls_cluster, tmp_path, fmu_path):
    from distributed import Client

    address, certs, workers = tls_cluster["address"], tls_cluster["certs"], tls_cluster["workers"]
    path = write_sweep(tmp_path / "speeds.toml", DOCUMENT)
    proc = sweep_cli(path, tmp_path / "local", "--jobs", "1", "--no-cache", "--fmu", fmu_path, env=_environment())
    assert proc.returncode == 0, proc.stderr[-3000:]
    local = (tmp_path / "local" / "sweep.csv").read_bytes()
    assert local.count(b"\n") == 1 + 6 * 2 and b",ok\n" in local

    # 1. the TLS settings as a Dask configuration file (DASK_CONFIG)
    config = tmp_path / "dask-config"
    config.mkdir()
    (config / "distributed.yaml").write_text(json.dumps({"distributed": {"comm": {
        "require-encryption": True,
        "tls": {"ca-file": str(certs / "ca.pem"),
                "client": {"cert": str(certs / "client.pem"), "key": str(certs / "client.key")}}}}}))
    with Client(address, security=client_security(certs), timeout="30s") as client:
        client.wait_for_workers(2, timeout=120)
        names = {addr: info["name"] for addr, info in client.scheduler_info()["workers"].items()}
        assert sorted(names.values()) == ["w1", "w2"]
        assert all(addr.startswith("tls://10.213.") for addr in names), names
        proc = sweep_cli(path, tmp_path / "tls", "--scheduler", address, "--no-cache", "--fmu", fmu_path,
                         env=_environment(DASK_CONFIG=str(config)))
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert (tmp_path / "tls" / "sweep.csv").read_bytes() == local
        assert all((tmp_path / "tls" / "points" / f"p{i:03d}" / "nominal.csv").is_file() for i in range(6))

        # 2. the settings as environment variables, and a worker SIGKILLed while it runs a point
        sweep = subprocess.Popen([sys.executable, "-m", "pycontrol", "sweep", str(path), "--out", str(tmp_path / "kill"),
                                  "--scheduler", address, "--no-cache", "--fmu", str(fmu_path)],
                                 env=tls_environment(certs), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 start_new_session=True)
        try:
            def busy():
                for addr, keys in client.processing().items():
                    if any(str(k).startswith("point-") for k in keys):
                        return names[addr]
                return None

            victim = _wait_for(busy, timeout=300, what="a worker running a point")
            workers[victim].send_signal(signal.SIGKILL)
            workers[victim].wait(timeout=30)
            _, stderr = sweep.communicate(timeout=600)
        finally:
            if sweep.poll() is None:
                os.killpg(sweep.pid, signal.SIGKILL)
                sweep.wait()
        assert workers[victim].returncode == -signal.SIGKILL
        assert sweep.returncode == 0, stderr.decode()[-3000:]
        assert (tmp_path / "kill" / "sweep.csv").read_bytes() == local
        assert len(client.scheduler_info()["workers"]) == 1
