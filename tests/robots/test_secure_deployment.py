"""The secured deployment (deploy/zenoh/secure-*.json5): TLS with mutual authentication and
zenoh access control. Certificates are made here (the `cryptography` package), sessions are
real zenoh sessions on loopback using the shipped config files with only paths and endpoints
replaced."""
import datetime
import ipaddress
import json
import os
import queue
import time

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from robot_procs import REPO, free_port
from runtime.platform.transport import Transport

pytestmark = pytest.mark.integration
ZENOH_DIR = os.path.join(REPO, "deploy", "zenoh")
KEY = "smartswarm/lab/robot/1/radio"


def _name(cn):
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _cert(cn, key, issuer_cn, issuer_key, *, ca=False):
    now = datetime.datetime.now(datetime.timezone.utc)
    b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(issuer_cn))
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=1))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if not ca:
        b = b.add_extension(x509.SubjectAlternativeName(
            [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
            critical=False)
    return b.sign(issuer_key, hashes.SHA256())


def _write(d, name, cert, key):
    with open(d / f"{name}.pem", "wb") as f:
        f.write(cert.public_bytes(serialization.Encoding.PEM))
    with open(d / f"{name}-key.pem", "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A lab CA with the router, two robots (robot-1 listed in the ACL, visitor not), and an
    outsider whose certificate comes from another CA."""
    d = tmp_path_factory.mktemp("tls")
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _cert("lab CA", ca_key, "lab CA", ca_key, ca=True)
    with open(d / "lab-ca.pem", "wb") as f:
        f.write(ca.public_bytes(serialization.Encoding.PEM))
    for cn in ("router", "robot-1", "visitor"):
        k = ec.generate_private_key(ec.SECP256R1())
        _write(d, cn, _cert(cn, k, "lab CA", ca_key), k)
    other_key = ec.generate_private_key(ec.SECP256R1())
    k = ec.generate_private_key(ec.SECP256R1())
    _write(d, "outsider", _cert("robot-2", k, "other CA", other_key), k)  # a listed name!
    return d


def _config(name, **replace):
    cfg = zenoh.Config.from_file(os.path.join(ZENOH_DIR, name))
    for key, value in replace.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def _client(pki, endpoint, who):
    tls = "transport/link/tls/"
    return Transport(_config("secure-robot.json5", **{
        "connect/endpoints": [endpoint], tls + "root_ca_certificate": str(pki / "lab-ca.pem"),
        tls + "connect_certificate": str(pki / f"{who}.pem"),
        tls + "connect_private_key": str(pki / f"{who}-key.pem")}))


@pytest.fixture(scope="module")
def router(pki):
    endpoint = f"tls/localhost:{free_port()}"
    tls = "transport/link/tls/"
    tx = Transport(_config("secure-router.json5", **{
        "listen/endpoints": [endpoint.replace("localhost", "127.0.0.1")],
        tls + "root_ca_certificate": str(pki / "lab-ca.pem"),
        tls + "listen_certificate": str(pki / "router.pem"),
        tls + "listen_private_key": str(pki / "router-key.pem")}))
    yield endpoint
    tx.close()


def _hears(sub, payload, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if sub.queue.get(timeout=0.1)[1] == payload:
                return True
        except queue.Empty:
            pass
    return False


def _collect(sub, enough, timeout):
    """Every payload ``sub`` gets until ``enough(payloads)`` or ``timeout`` s."""
    got = []
    end = time.monotonic() + timeout
    while time.monotonic() < end and not enough(got):
        try:
            got.append(sub.queue.get(timeout=0.1)[1])
        except queue.Empty:
            pass
    return got


def _put_until_heard(pub, sub, payload, timeout=30.0):
    """Publish every 0.2 s until ``sub`` hears it (subscriptions propagate asynchronously)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        pub.put(KEY, payload)
        if _hears(sub, payload, 0.2):
            return True
    return False


def test_a_lab_robot_publishes_and_reads_the_swarm(pki, router):
    a, b = _client(pki, router, "robot-1"), _client(pki, router, "robot-1")
    try:
        assert a.connected() and b.connected()
        sub = b.subscribe("smartswarm/**")
        assert _put_until_heard(a, sub, b"hello")
    finally:
        a.close()
        b.close()


def test_a_certificate_of_another_ca_cannot_even_connect(pki, router):
    with pytest.raises(zenoh.ZError):
        _client(pki, router, "outsider")


def test_no_certificate_cannot_connect(pki, router):
    tls = "transport/link/tls/"
    cfg = _config("secure-robot.json5", **{"connect/endpoints": [router],
                                           tls + "root_ca_certificate": str(pki / "lab-ca.pem"),
                                           tls + "enable_mtls": False})
    with pytest.raises(zenoh.ZError):
        Transport(cfg)


def test_a_lab_certificate_not_in_the_access_list_can_neither_publish_nor_read(pki, router):
    robot, visitor = _client(pki, router, "robot-1"), _client(pki, router, "visitor")
    try:
        assert visitor.connected()  # authenticated (lab CA) but not authorised (ACL)
        mine = robot.subscribe("smartswarm/**")
        theirs = visitor.subscribe("smartswarm/**")
        # The robot's own traffic flows (proof the subscription is up) ...
        assert _put_until_heard(robot, mine, b"from-robot")
        # ... the visitor never hears it, and nothing the visitor puts reaches the robot.
        for _ in range(10):
            visitor.put(KEY, b"from-visitor")
            robot.put(KEY, b"from-robot-2")
            time.sleep(0.1)
        seen = _collect(mine, lambda got: got.count(b"from-robot-2") == 10, 30.0)
        assert seen.count(b"from-robot-2") == 10 and b"from-visitor" not in seen
        # It reads nothing of the swarm (only its own puts, delivered inside its own session).
        assert set(_collect(theirs, lambda got: False, 1.0)) <= {b"from-visitor"}
    finally:
        robot.close()
        visitor.close()
