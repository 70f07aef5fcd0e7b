"""The Fast DDS of these wheels has no DDS-Security; this module pins the evidence.

ros-fastdds 3.2.3 (libfastdds 3.2.2) and ros-rmw-fastrtps-* 9.3.3 are built without
-DSECURITY=ON: libfastdds holds none of the built-in plugins (authentication PKIDH, access
control Permissions, cryptography AESGCMGMAC), rmw_fastrtps refuses an SROS2 keystore at
create_node ("This Fast DDS version doesn't have the security libraries"), and the dds.sec.*
properties of a Fast DDS XML profile are ignored without a word: the participant comes up
insecure. So the graph's only protection is where DDS is bound (config/fastdds.xml holds it to
loopback, test_loopback.py) and the network around it (the README's Security section).

Each test fails the day a wheel brings the plugins. Then SROS2 (ROS_SECURITY_*) becomes usable,
and the README's Security section and this module are to be rewritten.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV_LIB = Path(sys.prefix) / 'lib'
ENCLAVE = '/robosalmon'
# rmw_fastrtps_shared_cpp's participant.cpp, the #else branch of HAVE_SECURITY
NO_SECURITY = "This Fast DDS version doesn't have the security libraries"
SECURITY_VARS = ('ROS_SECURITY_ENABLE', 'ROS_SECURITY_STRATEGY', 'ROS_SECURITY_KEYSTORE',
                 'ROS_SECURITY_ENCLAVE_OVERRIDE')

# rclpy.init + one node (the node creates the DDS participant). Prints NODE_UP and the local
# addresses of the process's UDP sockets (from /proc), or CREATE_NODE_FAILED and exits 3.
PROBE = """
import os, sys
import rclpy
from rclpy.node import Node

rclpy.init()
try:
    node = Node('security_probe')
except Exception as exc:
    print('CREATE_NODE_FAILED', exc, flush=True)
    sys.exit(3)
inodes = {os.readlink(f'/proc/self/fd/{fd}')[8:-1] for fd in os.listdir('/proc/self/fd')
          if os.path.islink(f'/proc/self/fd/{fd}')}
addresses = set()
with open('/proc/self/net/udp') as table:
    for line in table.read().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            addresses.add('.'.join(str(b) for b in bytes.fromhex(fields[1][:8])[::-1]))
print('NODE_UP', ' '.join(sorted(addresses)), flush=True)
node.destroy_node()
rclpy.shutdown()
"""

# A profile like config/fastdds.xml (shared memory, UDP held to 127.0.0.1) plus the three
# built-in plugins, whose files do not exist: a security build fails to create the participant.
SECURE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor><transport_id>shm</transport_id><type>SHM</type>
      </transport_descriptor>
      <transport_descriptor><transport_id>udp_loopback</transport_id><type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="secure" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>shm</transport_id><transport_id>udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <propertiesPolicy><properties>{properties}
          <property><name>fastdds.type_propagation</name><value>disabled</value></property>
        </properties></propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
SECURE_PROPERTIES = {
    'dds.sec.auth.plugin': 'builtin.PKI-DH',
    'dds.sec.auth.builtin.PKI-DH.identity_ca': 'identity_ca.cert.pem',
    'dds.sec.auth.builtin.PKI-DH.identity_certificate': 'cert.pem',
    'dds.sec.auth.builtin.PKI-DH.private_key': 'key.pem',
    'dds.sec.access.plugin': 'builtin.Access-Permissions',
    'dds.sec.access.builtin.Access-Permissions.permissions_ca': 'permissions_ca.cert.pem',
    'dds.sec.access.builtin.Access-Permissions.governance': 'governance.p7s',
    'dds.sec.access.builtin.Access-Permissions.permissions': 'permissions.p7s',
    'dds.sec.crypto.plugin': 'builtin.AES-GCM-GMAC',
}

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds>
  <domain_access_rules><domain_rule>
    <domains><id_range><min>0</min><max>232</max></id_range></domains>
    <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
    <enable_join_access_control>true</enable_join_access_control>
    <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
    <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
    <rtps_protection_kind>SIGN</rtps_protection_kind>
    <topic_access_rules><topic_rule>
      <topic_expression>*</topic_expression>
      <enable_discovery_protection>true</enable_discovery_protection>
      <enable_liveliness_protection>true</enable_liveliness_protection>
      <enable_read_access_control>true</enable_read_access_control>
      <enable_write_access_control>true</enable_write_access_control>
      <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
      <data_protection_kind>ENCRYPT</data_protection_kind>
    </topic_rule></topic_access_rules>
  </domain_rule></domain_access_rules>
</dds>
"""
PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds>
  <permissions><grant name="{enclave}">
    <subject_name>CN={enclave}</subject_name>
    <validity><not_before>2024-01-01T00:00:00</not_before>
      <not_after>2034-01-01T00:00:00</not_after></validity>
    <allow_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <publish><topics><topic>*</topic></topics></publish>
      <subscribe><topics><topic>*</topic></topics></subscribe>
    </allow_rule>
    <default>DENY</default>
  </grant></permissions>
</dds>
"""


def _openssl(*args: str | Path) -> None:
    done = subprocess.run(['openssl', *map(str, args)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 0, f'openssl {args[0]}: {done.stderr}'


def build_keystore(root: Path, enclave: str = ENCLAVE) -> Path:
    """An SROS2-layout keystore (one CA for identity and permissions, as `ros2 security`
    makes it) with one enclave; checked with openssl so that a refusal is not the keystore's
    fault. Returns the keystore."""
    if shutil.which('openssl') is None:
        pytest.skip('openssl is not installed: it builds the test keystore')
    private = root / 'private'
    enclave_dir = root / 'enclaves' / enclave.lstrip('/')
    private.mkdir(parents=True)
    enclave_dir.mkdir(parents=True)
    ca_key, ca_cert = private / 'ca.key.pem', root / 'ca.cert.pem'
    _openssl('ecparam', '-name', 'prime256v1', '-genkey', '-noout', '-out', ca_key)
    _openssl('req', '-new', '-x509', '-sha256', '-days', '3650', '-key', ca_key,
             '-subj', '/CN=robosalmon test CA', '-out', ca_cert)
    key, csr, cert = enclave_dir / 'key.pem', private / 'enclave.csr', enclave_dir / 'cert.pem'
    _openssl('ecparam', '-name', 'prime256v1', '-genkey', '-noout', '-out', key)
    _openssl('req', '-new', '-sha256', '-key', key, '-subj', '/CN=' + enclave.replace('/', r'\/'),
             '-out', csr)
    _openssl('x509', '-req', '-sha256', '-days', '3650', '-in', csr, '-CA', ca_cert,
             '-CAkey', ca_key, '-CAcreateserial', '-out', cert)
    for name in ('identity_ca.cert.pem', 'permissions_ca.cert.pem'):
        shutil.copy(ca_cert, enclave_dir / name)
    documents = {'governance': GOVERNANCE, 'permissions': PERMISSIONS.format(enclave=enclave)}
    for name, text in documents.items():
        (private / f'{name}.xml').write_text(text)
        _openssl('smime', '-sign', '-text', '-in', private / f'{name}.xml',
                 '-out', enclave_dir / f'{name}.p7s', '-signer', ca_cert, '-inkey', ca_key)
        _openssl('smime', '-verify', '-in', enclave_dir / f'{name}.p7s', '-CAfile', ca_cert,
                 '-out', os.devnull)
    _openssl('verify', '-CAfile', ca_cert, cert)
    return root


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in SECURITY_VARS}
    env.pop('RMW_IMPLEMENTATION', None)
    env.update(ROS_DOMAIN_ID=os.environ['ROS_DOMAIN_ID'],  # this worker's, from conftest.py
               ROS_LOG_DIR=str(tmp_path / 'ros_log'), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTDDS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds.xml'))
    env.update(extra)
    return env


def _probe(env: dict[str, str]) -> tuple[int, str]:
    done = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                          text=True, timeout=60, check=False)
    return done.returncode, done.stdout + done.stderr


def _enforce_env(tmp_path: Path) -> dict[str, str]:
    return _env(tmp_path, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
                ROS_SECURITY_KEYSTORE=str(build_keystore(tmp_path / 'keystore')),
                ROS_SECURITY_ENCLAVE_OVERRIDE=ENCLAVE)


def test_sros2_keystore_is_refused(tmp_path: Path) -> None:
    """Enforce with a complete, valid enclave: rcl finds it, rmw_fastrtps refuses it."""
    code, out = _probe(_enforce_env(tmp_path))
    assert code == 3, out
    assert 'Found security directory' in out, out
    assert NO_SECURITY in out, out
    assert 'NODE_UP' not in out, out


def test_permissive_strategy_is_refused_too(tmp_path: Path) -> None:
    """The check is the keystore's presence, not the strategy: Permissive fails the same way."""
    env = _enforce_env(tmp_path)
    env['ROS_SECURITY_STRATEGY'] = 'Permissive'
    code, out = _probe(env)
    assert code == 3, out
    assert NO_SECURITY in out, out


def test_same_node_without_security_comes_up(tmp_path: Path) -> None:
    """The control: the probe itself works, and only on loopback (config/fastdds.xml)."""
    code, out = _probe(_env(tmp_path))
    assert code == 0, out
    assert 'NODE_UP 127.0.0.1' in out, out


def test_profile_security_properties_are_silently_ignored(tmp_path: Path) -> None:
    """dds.sec.* in a profile, every file missing: no error, no warning, an insecure node.
    The node's sockets on 127.0.0.1 (not Fast DDS's default 0.0.0.0) show the profile was
    loaded."""
    missing = tmp_path / 'no_such_keystore'
    values = {name: value if name.endswith('.plugin') else f'file://{missing}/{value}'
              for name, value in SECURE_PROPERTIES.items()}
    properties = ''.join(f'<property><name>{name}</name><value>{value}</value></property>'
                         for name, value in values.items())
    profile = tmp_path / 'secure_profile.xml'
    profile.write_text(SECURE_PROFILE.format(properties=properties))
    code, out = _probe(_env(tmp_path, FASTDDS_DEFAULT_PROFILES_FILE=str(profile)))
    assert code == 0, out
    up = [line for line in out.splitlines() if line.startswith('NODE_UP ')]
    assert up, out
    assert set(up[0].split()[1:]) <= {'127.0.0.1', '239.255.0.1'}, out
    assert 'Error' not in out and 'security' not in out.lower(), out


def _library(pattern: str) -> bytes:
    found = sorted(VENV_LIB.glob(pattern))
    assert found, f'no {pattern} in {VENV_LIB}: run make setup'
    return found[0].resolve().read_bytes()


def test_libraries_have_no_security_plugins() -> None:
    """libfastdds: neither the plugin classes (mangled names, as in its symbol tables) nor the
    plugin names SecurityPluginFactory compares against; its other internals are there
    (RTPSParticipantImpl, the always-built security:: attribute types), so visibility does not
    hide them. rmw_fastrtps_shared_cpp was compiled with its no-security branch, and the
    config.hpp the build installed says so."""
    config = Path(sys.prefix) / 'include' / 'fastdds' / 'config.hpp'
    assert '#define HAVE_SECURITY 0' in config.read_text(), config
    fastdds = _library('libfastdds.so*')
    namespace = b'8eprosima7fastdds4rtps8security'
    assert fastdds.count(b'8eprosima7fastdds4rtps19RTPSParticipantImpl') > 50
    assert namespace + b'26EndpointSecurityAttributes' in fastdds
    absent = [namespace + b'5PKIDH', namespace + b'11Permissions', namespace + b'10AESGCMGMAC',
              namespace + b'15SecurityManager', namespace + b'21SecurityPluginFactory',
              b'builtin.PKI-DH', b'builtin.Access-Permissions', b'builtin.AES-GCM-GMAC',
              b'dds.sec.auth.plugin']
    assert [name for name in absent if name in fastdds] == []
    assert NO_SECURITY.encode() in _library('librmw_fastrtps_shared_cpp.so*')
