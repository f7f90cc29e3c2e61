"""A formation's certificates and its TLS profile: ``scripts/certs.sh COMMAND ...``.

A secure formation (``scripts/node.sh ... --network secure``, docs/security.md)
runs Fast DDS over TCPv4 with TLS and mutual certificate verification: a node
joins only with a certificate signed by the formation's own certificate
authority (CA).  This module makes them, with the ``cryptography`` package:

* ``ca DIR [--name NAME] [--days N]``: the CA, ``DIR/ca.key.pem`` (mode 0600;
  keep it off the robots) and ``DIR/ca.cert.pem``;
* ``host DIR NAME ROLE... [--days N]``: one host's folder ``DIR/NAME`` with
  ``key.pem`` (0600), ``cert.pem`` (signed by the CA of ``DIR``, naming the host's roles:
  :mod:`triflex_bringup.roles`) and a copy of ``ca.cert.pem``: the folder to copy to that
  machine (``--certs``);
* ``check HOSTDIR``: the checks :func:`check_host` makes before a node starts;
* ``profile HOSTDIR (--listen PORT | --hub HOST[:PORT]) [--domain D]``: prints
  the Fast DDS XML profile of :func:`profile_xml` (for ``ros2`` command-line
  checks from a machine of the formation, docs/security.md).

Keys are ECDSA P-256 and certificates are signed with SHA-256.  Fast DDS checks
no host name, so what admits a host is only its CA: use one per formation.  What a member
may write is its certificate's roles (``urn:triflex:role:ROLE`` subject alternative names),
judged by the gate; a node is started only with a certificate that names its role.

The hub (the simulator) does no TLS itself: its participant listens in plain TCP on
``127.0.0.1:PORT``, announcing the machine's public addresses at that port, where the
gate of :mod:`triflex_bringup.gate` does the mutual TLS (a stranger's connection that
closes or fails its handshake stalls Fast DDS's own TLS acceptor, docs/security.md).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import sys
from pathlib import Path
from typing import List, Optional, Sequence, Tuple
from xml.sax.saxutils import escape

from triflex_bringup import paths
from triflex_bringup import roles as roles_mod

__all__ = ['KEY', 'CERT', 'CA_CERT', 'CA_KEY', 'make_ca', 'make_host', 'self_signed',
           'check_host', 'roles_of', 'node_role_problem', 'tls_port', 'parse_hub',
           'hub_problems', 'profile_xml', 'secure_env',
           'OPENSSL_CONF', 'GATED_TRANSPORT', 'main']

KEY, CERT, CA_CERT, CA_KEY = 'key.pem', 'cert.pem', 'ca.cert.pem', 'ca.key.pem'
#: The process-wide OpenSSL configuration every secure node runs with: it makes
#: the listening side require a client certificate (Fast DDS's acceptor does not).
OPENSSL_CONF = paths.CONFIG / 'openssl_mutual.cnf'
#: The transport of a hub behind the gate (plain TCP on loopback).
GATED_TRANSPORT = 'triflex_hub_loopback'


def _crypto():
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


def _write(path: Path, data: bytes, private: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, 'wb') as f:
        f.write(data)


def _key_pem(key) -> bytes:
    _, _, serialization, _, _, _ = _crypto()
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert(subject: str, key, issuer: str, issuer_key, days: float, ca: bool,
          roles: Sequence[str] = ()):
    x509, hashes, _, _, eku, NameOID = _crypto()
    now = datetime.datetime.now(datetime.timezone.utc)
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
               .issuer_name(issuer if isinstance(issuer, x509.Name) else
                            x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer)]))
               .public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + datetime.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None),
                              critical=True))
    if ca:
        builder = builder.add_extension(x509.KeyUsage(
            digital_signature=True, content_commitment=False, key_encipherment=False,
            data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
            encipher_only=False, decipher_only=False), critical=True)
    else:
        # every node is both a TLS server (it may listen) and a client (it may connect)
        builder = builder.add_extension(x509.ExtendedKeyUsage(
            [eku.SERVER_AUTH, eku.CLIENT_AUTH]), critical=False)
        try:
            ipaddress.ip_address(subject)
            name = x509.IPAddress(ipaddress.ip_address(subject))
        except ValueError:
            name = x509.DNSName(subject)
        uris = [x509.UniformResourceIdentifier(roles_mod.ROLE_URI + r) for r in roles]
        builder = builder.add_extension(x509.SubjectAlternativeName([name] + uris),
                                        critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _new_key():
    _, _, _, ec, _, _ = _crypto()
    return ec.generate_private_key(ec.SECP256R1())


def make_ca(directory, name: str = 'triflex formation CA', days: float = 3650) -> Path:
    """Make a CA in ``directory`` (``ca.key.pem``, ``ca.cert.pem``) and return its path.

    An existing CA is never replaced.

    Raises
    ------
    FileExistsError
        If ``directory`` already holds a CA key.
    """
    _, _, serialization, _, _, _ = _crypto()
    d = Path(directory)
    if (d / CA_KEY).exists():
        raise FileExistsError(f'{d / CA_KEY} exists: one CA per formation, not replaced')
    key = _new_key()
    cert = _cert(name, key, name, key, days, ca=True)
    _write(d / CA_KEY, _key_pem(key), private=True)
    _write(d / CA_CERT, cert.public_bytes(serialization.Encoding.PEM))
    return d / CA_CERT


def make_host(directory, name: str, roles: Sequence[str], days: float = 365) -> Path:
    """Make host ``name``'s folder ``directory/name`` and return it.

    The folder holds ``key.pem``, ``cert.pem`` signed by the CA of ``directory`` and naming
    ``roles`` (:mod:`triflex_bringup.roles`: ``agent3`` for robot 3, ``simulator`` and
    ``monitor`` for a laptop that runs both, ``viewer`` to read only), and ``ca.cert.pem``.

    Raises
    ------
    FileNotFoundError
        If ``directory`` holds no CA (:func:`make_ca` first).
    ValueError
        If ``name`` is not a plain folder name, or ``roles`` is empty or names no role.
    """
    roles = roles_mod.check_roles([roles] if isinstance(roles, str) else roles)
    x509, _, serialization, _, _, _ = _crypto()
    d = Path(directory)
    if not name or '/' in name or name in ('.', '..'):
        raise ValueError(f'a host name is a plain folder name, not {name!r}')
    if not (d / CA_KEY).exists():
        raise FileNotFoundError(f'no CA in {d} (scripts/certs.sh ca {d} first)')
    ca_key = serialization.load_pem_private_key((d / CA_KEY).read_bytes(), None)
    ca_pem = (d / CA_CERT).read_bytes()
    ca = x509.load_pem_x509_certificate(ca_pem)
    key = _new_key()
    cert = _cert(name, key, ca.subject, ca_key, days, ca=False, roles=roles)
    host = d / name
    _write(host / KEY, _key_pem(key), private=True)
    _write(host / CERT, cert.public_bytes(serialization.Encoding.PEM))
    _write(host / CA_CERT, ca_pem)
    return host


def self_signed(directory, name: str = 'stranger', days: float = 365) -> Path:
    """Make a host folder whose certificate signs itself (a stranger's, for the tests).

    ``ca.cert.pem`` is left for the caller to choose.
    """
    _, _, serialization, _, _, _ = _crypto()
    key = _new_key()
    cert = _cert(name, key, name, key, days, ca=False)
    d = Path(directory)
    _write(d / KEY, _key_pem(key), private=True)
    _write(d / CERT, cert.public_bytes(serialization.Encoding.PEM))
    return d


def check_host(directory) -> List[str]:
    """Say what is wrong with host folder ``directory``, one line each (empty: fit to join).

    It must hold ``key.pem``, ``cert.pem`` and ``ca.cert.pem``, the key must be the
    certificate's, the certificate signed by that CA and valid now, and the key readable
    by its owner only.  Fast DDS itself would run a node whose TLS set-up fails as plain
    TCP ("using TCP transport without security"), so the nodes are not started with a
    folder that fails here.
    """
    x509, _, serialization, ec, _, _ = _crypto()
    d = Path(directory)
    if not d.is_dir():
        return [f'no certificate folder {d} (scripts/certs.sh host CA_DIR NAME makes one)']
    missing = [n for n in (KEY, CERT, CA_CERT) if not (d / n).is_file()]
    if missing:
        return [f'{d} has no {", ".join(missing)}']
    problems = []
    try:
        key = serialization.load_pem_private_key((d / KEY).read_bytes(), None)
        cert = x509.load_pem_x509_certificate((d / CERT).read_bytes())
        ca = x509.load_pem_x509_certificate((d / CA_CERT).read_bytes())
    except (ValueError, TypeError) as exc:
        return [f'{d}: unreadable key or certificate ({exc})']
    pub = serialization.PublicFormat.SubjectPublicKeyInfo
    enc = serialization.Encoding.PEM
    if key.public_key().public_bytes(enc, pub) != cert.public_key().public_bytes(enc, pub):
        problems.append(f'{d / KEY} is not the key of {d / CERT}')
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, Exception) as exc:     # InvalidSignature has no message
        problems.append(f'{d / CERT} is not signed by {d / CA_CERT} '
                        f'({type(exc).__name__}{": " + str(exc) if str(exc) else ""})')
    now = datetime.datetime.now(datetime.timezone.utc)
    for what, c in (('certificate', cert), ('CA certificate', ca)):
        if not c.not_valid_before_utc <= now <= c.not_valid_after_utc:
            problems.append(f'the {what} is valid from {c.not_valid_before_utc:%Y-%m-%d} to '
                            f'{c.not_valid_after_utc:%Y-%m-%d}, not now')
    if (d / KEY).stat().st_mode & 0o077:
        problems.append(f'{d / KEY} is readable by others (chmod 600 it)')
    return problems


def roles_of(directory) -> frozenset:
    """Return the roles the certificate of host folder ``directory`` names (none: empty).

    Raises
    ------
    OSError, ValueError
        If the certificate cannot be read.
    """
    x509 = _crypto()[0]
    cert = x509.load_pem_x509_certificate((Path(directory) / CERT).read_bytes())
    try:
        names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return frozenset()
    return roles_mod.roles_of_uris(names.get_values_for_type(x509.UniformResourceIdentifier))


def node_role_problem(directory, node: str) -> Optional[str]:
    """Why the certificate of host folder ``directory`` may not run node ``node``, or None.

    ``node`` is a role of ``scripts/node.sh`` (``simulator``, ``agent2``, ``relay2``,
    ``monitor``); it needs the role that writes its topics (:func:`roles.node_role`).
    """
    needed = roles_mod.node_role(node)
    try:
        have = roles_of(directory)
    except (OSError, ValueError) as exc:
        return f'{directory}: unreadable certificate ({exc})'
    if needed is None or needed in have:
        return None
    if not have:
        return (f'{Path(directory) / CERT} names no role (made before roles were): the gate '
                f'would take nothing {node} writes; make it again with scripts/certs.sh host '
                f'CA_DIR NAME {needed}')
    return (f'{Path(directory) / CERT} names the roles {", ".join(sorted(have))}, not '
            f'{needed}: {node} needs a certificate of role {needed} (scripts/certs.sh host '
            f'CA_DIR NAME {needed})')


def tls_port(domain) -> int:
    """Return the hub's default TCP port in ROS domain ``domain``.

    7400 + 250 d + 200, inside the domain's block of RTPS ports (docs/security.md).
    """
    return 7400 + 250 * int(domain) + 200


def parse_hub(hub: str, domain) -> Tuple[str, int]:
    """``HOST[:PORT]`` as (IPv4 address, port); the port defaults to :func:`tls_port`.

    Raises
    ------
    ValueError
        If HOST is not an IPv4 address (Fast DDS's TCPv4 locators take
        addresses) or PORT is not a port.
    """
    host, _, port = hub.strip().partition(':')
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        raise ValueError(f'--hub takes an IPv4 address[:port], not {hub!r}') from None
    try:
        number = int(port) if port else tls_port(domain)
    except ValueError:
        raise ValueError(f'--hub {hub!r}: the port is not a number') from None
    if not 1 <= number <= 65535:
        raise ValueError(f'--hub {hub!r}: no port {number}')
    return host, number


def _transport_xml(d: Path, listen: Optional[int]) -> str:
    """Return the TCPv4 transport with TLS of host folder ``d``, listening on ``listen``."""
    listening = (f'\n      <listening_ports><port>{int(listen)}</port></listening_ports>'
                 if listen is not None else '')
    return f'''
    <transport_descriptor>
      <transport_id>triflex_tls</transport_id>
      <type>TCPv4</type>{listening}
      <enable_tcp_nodelay>true</enable_tcp_nodelay>
      <tls>
        <private_key_file>{escape(str(d / KEY))}</private_key_file>
        <cert_chain_file>{escape(str(d / CERT))}</cert_chain_file>
        <verify_file>{escape(str(d / CA_CERT))}</verify_file>
        <verify_mode>
          <verify>VERIFY_PEER</verify>
          <verify>VERIFY_FAIL_IF_NO_PEER_CERT</verify>
        </verify_mode>
        <options>
          <option>DEFAULT_WORKAROUNDS</option>
          <option>SINGLE_DH_USE</option>
          <option>NO_SSLV2</option>
          <option>NO_SSLV3</option>
          <option>NO_TLSV1</option>
          <option>NO_TLSV1_1</option>
        </options>
      </tls>
    </transport_descriptor>'''


def _loopback_transport_xml(listen: int) -> str:
    """Return the gated hub's TCPv4 transport: plain TCP on ``127.0.0.1:listen`` only."""
    return f'''
    <transport_descriptor>
      <transport_id>{GATED_TRANSPORT}</transport_id>
      <type>TCPv4</type>
      <listening_ports><port>{int(listen)}</port></listening_ports>
      <interfaces>
        <allowlist>
          <interface name="lo"/>
        </allowlist>
      </interfaces>
      <enable_tcp_nodelay>true</enable_tcp_nodelay>
    </transport_descriptor>'''


def _locators_xml(tag: str, addresses: Sequence[str], port: int, indent: str) -> str:
    """Return a locator list ``tag`` of TCPv4 ``addresses`` on physical port ``port``."""
    one = (f'{indent}  <locator><tcpv4><address>{{}}</address><physical_port>{int(port)}'
           '</physical_port></tcpv4></locator>')
    body = '\n'.join(one.format(escape(a)) for a in addresses)
    return f'\n{indent}<{tag}>\n{body}\n{indent}</{tag}>'


def _builtin_xml(hub: Optional[Tuple[str, int]],
                 announced: Optional[Tuple[Sequence[str], int]] = None) -> str:
    """Return the discovery set-up: announced each 1 s, ``hub`` the initial peer if given.

    ``announced``: the gated hub's ``(addresses, port)``, its metatraffic locators.
    """
    peers = ''
    if hub is not None:
        peers = f'''
        <initialPeersList>
          <locator>
            <tcpv4>
              <address>{escape(hub[0])}</address>
              <physical_port>{int(hub[1])}</physical_port>
            </tcpv4>
          </locator>
        </initialPeersList>'''
    if announced is not None:
        peers += _locators_xml('metatrafficUnicastLocatorList', *announced, ' ' * 8)
    # announced each 1 s, as in scripts/lib/fastdds_*.xml (docs/hosts.md)
    return f'''
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>{peers}
      </builtin>'''


def profile_xml(certs, listen: Optional[int] = None,
                hub: Optional[Tuple[str, int]] = None,
                gate: Optional[Sequence[str]] = None) -> str:
    """Return the Fast DDS profile of a secure node: TCPv4 only, with TLS or behind the gate.

    No UDP, no shared memory; it listens on ``listen`` (the hub) and/or connects to
    ``hub`` (``(address, port)``).  The TLS set-up: the host's key and certificate, the
    formation's CA as the only one trusted, peers verified (``VERIFY_PEER`` and
    ``VERIFY_FAIL_IF_NO_PEER_CERT``; the acceptor needs :data:`OPENSSL_CONF` as well),
    TLS 1.2 or newer, TCP_NODELAY.

    ``gate``: the public IPv4 addresses of a hub behind :mod:`triflex_bringup.gate`.  Its
    participant then listens on ``127.0.0.1:listen`` in plain TCP (no ``<tls>``: the gate,
    on each of ``gate`` at the same port, does the mutual TLS) and announces
    ``ADDRESS:listen`` for each address as its locators, where the members reach it.

    Raises
    ------
    ValueError
        If it neither listens nor connects, or ``gate`` is given without ``listen``, with
        ``hub``, or empty.
    """
    if listen is None and hub is None:
        raise ValueError('a secure node listens (the hub) or connects to the hub, or both')
    if gate is not None and (listen is None or hub is not None or not gate):
        raise ValueError('a hub behind the gate listens on a port, on at least one address, '
                         'and connects to no other hub')
    if gate is None:
        transport, tid = _transport_xml(Path(certs).resolve(), listen), 'triflex_tls'
        builtin, default = _builtin_xml(hub), ''
        note = f'mutual TLS only; run with OPENSSL_CONF={escape(str(OPENSSL_CONF))}'
    else:
        transport, tid = _loopback_transport_xml(listen), GATED_TRANSPORT
        builtin = _builtin_xml(None, (gate, listen))
        default = _locators_xml('defaultUnicastLocatorList', gate, listen, ' ' * 6)
        note = (f'plain TCP on 127.0.0.1:{int(listen)} behind the gate\n     '
                '(triflex_bringup/gate.py), which does the mutual TLS')
    return f'''<?xml version="1.0" encoding="UTF-8"?>
<!-- triflex's secure profile (triflex_bringup/certs.py, docs/security.md): TCPv4 with
     {note} -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>{transport}
  </transport_descriptors>
  <participant profile_name="triflex_secure" is_default_profile="true">
    <rtps>{default}{builtin}
      <userTransports>
        <transport_id>{tid}</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="triflex_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
'''


def secure_env(role: str, env) -> Tuple[dict, List[str], List[str]]:
    """Return the secure set-up of node ``role`` from ``env`` (``--network secure``).

    The set-up is ``(changes to env, lines saying what it joins, problems)``.
    ``TRIFLEX_CERTS`` is the host folder, ``TRIFLEX_LISTEN`` the port the hub listens on
    (the simulator's default: :func:`tls_port`), ``TRIFLEX_HUB`` the hub that the other
    nodes connect to.  The changes are ``OPENSSL_CONF`` and the Fast DDS profile, which the
    caller writes to ``FASTRTPS_DEFAULT_PROFILES_FILE`` (key ``'profile_xml'``).

    A hub sits behind the gate (:mod:`triflex_bringup.gate`, on every public IPv4 address of
    the machine) unless ``TRIFLEX_GATE`` is ``off`` (Fast DDS's own TLS acceptor, which a
    stranger can stall: for the comparison of docs/security.md only); the changes then hold
    what the caller starts it with, key ``'gate'``: ``{'certs', 'port', 'addresses'}``.
    ``TRIFLEX_ROLES=off`` has the gate carry members' bytes without judging their roles (for
    the measurement of the check's cost only).  The node's certificate must name the role
    that writes its topics (:func:`node_role_problem`).
    """
    certs = env.get('TRIFLEX_CERTS', '')
    domain = env.get('ROS_DOMAIN_ID') or '0'
    problems = _environment_problems(env, certs)
    role_problem = node_role_problem(certs, role) if certs and not problems else None
    if role_problem:
        problems.append(role_problem)
    listen, hub, more = _endpoints(role, env, domain)
    problems += more
    gated = listen is not None and env.get('TRIFLEX_GATE', 'on') != 'off'
    addresses: List[str] = []
    if gated and not problems:
        addresses, more = _gate_addresses(hub)
        problems += more
    if problems:
        return {}, [], problems
    changes = {'OPENSSL_CONF': str(OPENSSL_CONF),
               'profile_xml': profile_xml(certs, listen, hub, addresses if gated else None)}
    if gated:
        changes['gate'] = {'certs': str(Path(certs).resolve()), 'port': listen,
                           'addresses': addresses}
    return changes, [_joins_line(role, certs, listen, hub, addresses)], []


def _environment_problems(env, certs: str) -> List[str]:
    """Return what is wrong with host folder ``certs`` and the set-up of ``env``."""
    problems = []
    if not certs:
        problems.append('--network secure needs --certs HOSTDIR (scripts/certs.sh host ...)')
    else:
        problems += check_host(certs)
    if env.get('ROS_STATIC_PEERS'):
        problems.append('ROS_STATIC_PEERS is for UDP discovery; the secure set-up connects '
                        'to --hub IP[:PORT] only (unset it)')
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET') != 'SUBNET':
        problems.append('the secure set-up needs ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (with '
                        'LOCALHOST the RMW adds shared memory and UDP, which bypass TLS)')
    for name in ('TRIFLEX_GATE', 'TRIFLEX_ROLES'):
        if env.get(name, 'on') not in ('on', 'off'):
            problems.append(f"{name} takes on (the default) or off, not {env[name]!r}")
    return problems


def _endpoints(role: str, env, domain) -> Tuple[Optional[int], Optional[Tuple[str, int]],
                                                List[str]]:
    """Return the port ``role`` listens on, the hub it joins (either may be None), problems."""
    listen = hub = None
    problems = []
    try:
        if env.get('TRIFLEX_LISTEN'):
            listen = parse_hub(f"127.0.0.1:{env['TRIFLEX_LISTEN']}", domain)[1]
        elif role == 'simulator' and not env.get('TRIFLEX_HUB'):
            listen = parse_hub(f'127.0.0.1:{tls_port(domain)}', domain)[1]
        if env.get('TRIFLEX_HUB'):
            hub = parse_hub(env['TRIFLEX_HUB'], domain)
            problems += hub_problems(hub[0])
        elif listen is None:
            problems.append(f'{role} connects to the hub: give --hub IP[:PORT] (the '
                            'simulator\'s machine), or --listen PORT to be the hub')
    except ValueError as exc:
        problems.append(str(exc))
    return listen, hub, problems


def hub_problems(address: str) -> List[str]:
    """Why a node cannot reach the hub at ``address`` (IPv4), one line each (empty: none).

    A hub's loopback address is its Fast DDS participant's, in plain TCP behind its gate:
    a node on the hub's own machine connects by the machine's address as the others do.
    """
    if ipaddress.IPv4Address(address).is_loopback:
        return [f'--hub {address}: on its loopback address the hub listens in plain TCP, '
                'behind its gate (docs/security.md); give the address of the hub\'s machine '
                'that the other machines give, also on that machine']
    return []


def _gate_addresses(hub: Optional[Tuple[str, int]]) -> Tuple[List[str], List[str]]:
    """Return the addresses the hub's gate serves (every public IPv4 one), and problems."""
    if hub is not None:
        return [], ['a hub behind the gate connects to no other hub: give --listen PORT or '
                    '--hub IP[:PORT], not both']
    from triflex_bringup.gate import public_addresses
    try:
        addresses = public_addresses()
    except OSError as exc:
        return [], [f'the gate cannot list this machine\'s addresses: {exc}']
    if not addresses:
        return [], ['the hub\'s gate found no IPv4 address on this machine (loopback aside) '
                    'for the other machines to reach it by']
    return addresses, []


def _joins_line(role: str, certs, listen: Optional[int], hub: Optional[Tuple[str, int]],
                addresses: Sequence[str]) -> str:
    """Return the line saying what a secure ``role`` joins: certificate, CA, hub, gate."""
    x509 = _crypto()[0]
    subject = x509.load_pem_x509_certificate((Path(certs) / CERT).read_bytes()).subject
    ca = x509.load_pem_x509_certificate((Path(certs) / CA_CERT).read_bytes()).subject
    parts = []
    if listen is not None:
        parts.append(f'listening on TCP port {listen} (the hub)')
    if addresses:
        parts[-1] += (' behind the gate on ' + ', '.join(f'{a}:{listen}' for a in addresses)
                      + f' (its Fast DDS on 127.0.0.1:{listen}, plain TCP)')
    elif listen is not None:
        parts[-1] += ' with Fast DDS\'s own TLS acceptor (TRIFLEX_GATE=off)'
    if hub is not None:
        parts.append(f'connecting to the hub {hub[0]}:{hub[1]}')
    return (f'[triflex] {role}: TLS (mutual): certificate {subject.rfc4514_string()} from '
            f'CA {ca.rfc4514_string()}, ' + ' and '.join(parts)
            + f'; OPENSSL_CONF={OPENSSL_CONF}')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``ros2 run triflex_bringup certs ca|host|check|profile ...`` (see the module)."""
    parser = argparse.ArgumentParser(prog='scripts/certs.sh',
                                     description="A formation's CA and host certificates.")
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('ca', help="make the formation's CA in DIR")
    p.add_argument('dir')
    p.add_argument('--name', default='triflex formation CA')
    p.add_argument('--days', type=float, default=3650)
    p = sub.add_parser('host', help="make host NAME's folder DIR/NAME, signed by DIR's CA")
    p.add_argument('dir')
    p.add_argument('name')
    p.add_argument('roles', nargs='+', metavar='ROLE',
                   help='what the host may write: simulator, monitor, agentK (agent K and '
                        'relay K), operator (parameter changes), viewer (read only)')
    p.add_argument('--days', type=float, default=365)
    p = sub.add_parser('check', help='check a host folder')
    p.add_argument('dir')
    p = sub.add_parser('profile', help='print the Fast DDS profile of a host folder')
    p.add_argument('dir')
    p.add_argument('--listen', type=int)
    p.add_argument('--hub')
    p.add_argument('--domain', default=os.environ.get('ROS_DOMAIN_ID') or '0')
    args = parser.parse_args(argv)
    try:
        if args.command == 'ca':
            print(make_ca(args.dir, args.name, args.days))
        elif args.command == 'host':
            print(make_host(args.dir, args.name, args.roles, args.days))
        elif args.command == 'check':
            problems = check_host(args.dir)
            for line in problems:
                print(f'[triflex] error: {line}', file=sys.stderr)
            if problems:
                return 2
            have = roles_of(args.dir)
            print(f'[triflex] {args.dir}: fit to join (key, certificate and CA agree); '
                  + (f"roles {', '.join(sorted(have))}" if have else
                     'no role: the gate takes from it only what any member may write'))
        else:
            hub = parse_hub(args.hub, args.domain) if args.hub else None
            problems = check_host(args.dir) + (hub_problems(hub[0]) if hub else [])
            if problems:
                for line in problems:
                    print(f'[triflex] error: {line}', file=sys.stderr)
                return 2
            sys.stdout.write(profile_xml(args.dir, args.listen, hub))
    except (OSError, ValueError) as exc:
        print(f'[triflex] error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
