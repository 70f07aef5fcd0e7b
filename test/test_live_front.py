"""The live view's front (issue 28, item 1): Host and Origin checked before the handshake, the
rest relayed to the Foxglove SDK's server. Real servers and a real client in this process: the
SDK's server on a loopback port, the front before it, a websockets client."""

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import foxglove
import pytest
from foxglove import Channel, Schema
from foxglove.websocket import Capability
from foxglove_client import SUBPROTOCOL, FoxgloveClient
from websockets.exceptions import InvalidStatus

from robosalmon_ros.live.front import (
    KEY_TOPIC_PREFIX,
    Front,
    FrontError,
    HostCheck,
    host_name,
    origin_allowed,
    origin_problem,
)

DEFAULT_ORIGINS = ('https://app.foxglove.dev', 'http://localhost:*', 'https://localhost:*',
                   'http://127.0.0.1:*', 'https://127.0.0.1:*')


def test_a_host_header_is_read_without_its_port() -> None:
    assert host_name('127.0.0.1:8765') == '127.0.0.1'
    assert host_name('LocalHost') == 'localhost'
    assert host_name('[::1]:8765') == '[::1]' and host_name('[::1]') == '[::1]'
    for bad in ('', ' ', ':8765', '[::1', '[::1]x', '[::1]:80a', 'host:port'):
        assert host_name(bad) is None, bad


def test_the_hosts_a_bind_lets_in() -> None:
    loopback = HostCheck('127.0.0.1')
    assert all(loopback(n) for n in ('127.0.0.1', 'localhost', '[::1]'))
    # DNS rebinding: a name of the attacker's that resolves to 127.0.0.1
    assert not loopback('evil.example.com') and not loopback('localhost.evil.example')
    assert not loopback('127.0.0.2') and not loopback('0.0.0.0')
    wildcard = HostCheck('0.0.0.0')
    assert wildcard('127.0.0.1') and wildcard('localhost')  # this machine's: bindable
    assert not wildcard('8.8.8.8') and not wildcard('evil.example.com')
    assert HostCheck('10.1.2.3')('10.1.2.3') and not HostCheck('10.1.2.3')('localhost')


def test_origins_match_scheme_host_and_port() -> None:
    assert origin_allowed('https://app.foxglove.dev', DEFAULT_ORIGINS)
    assert origin_allowed('http://localhost:8080', DEFAULT_ORIGINS)
    assert origin_allowed('http://localhost', DEFAULT_ORIGINS)  # (port *: any, or none)
    assert origin_allowed('https://127.0.0.1:3000', DEFAULT_ORIGINS)
    for foreign in ('http://evil.example.com', 'https://app.foxglove.dev.evil.example',
                    'http://app.foxglove.dev', 'https://app.foxglove.dev:8443', 'null',
                    'http://localhost.evil.example:80', 'file://', 'http://localhost:99999',
                    'https://app.foxglove.dev/path', ''):
        assert not origin_allowed(foreign, DEFAULT_ORIGINS), foreign
    assert not origin_allowed('https://app.foxglove.dev', ())
    # a browser leaves the default port out; a listed one is the same origin
    assert origin_allowed('https://app.foxglove.dev', ('https://app.foxglove.dev:443',))
    assert origin_allowed('http://127.0.0.1:80', ('http://127.0.0.1',))
    # a desktop app's page (file://) or a sandboxed one (null): only when listed as such
    assert origin_allowed('null', (*DEFAULT_ORIGINS, 'null'))
    assert origin_allowed('file://', ('file://',)) and not origin_allowed('file://', ('null',))
    assert not origin_allowed('http://[', DEFAULT_ORIGINS)  # (no parse: no match, no error)
    assert all(origin_problem(o) is None for o in (*DEFAULT_ORIGINS, 'null', 'file://'))
    for bad, says in (('app.foxglove.dev', 'is no origin'), ('ftp://x', 'is no origin'),
                      ('https://x/path', 'is no origin'), ('https://x:0', 'port'),
                      ('https://x:70000', 'port'), ('https://x:8a', 'port'),
                      ('https://*.example.com', 'is no origin'), ('http://[', 'is no origin')):
        problem = origin_problem(bad)
        assert problem is not None and says in problem, (bad, problem)


class Listener:
    """The SDK server's listener: what each client advertised, in order."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.advertised: list[tuple[int, str]] = []

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.advertised.append((int(client.id), str(channel.topic)))


@pytest.fixture(scope='module')
def served() -> Iterator[dict[str, Any]]:
    """The SDK's server with one channel, and the front before it (loopback, any port)."""
    context = foxglove.Context()
    listener = Listener()
    server = foxglove.start_server(name='front-test', host='127.0.0.1', port=0, context=context,
                                   capabilities=[Capability.ClientPublish],
                                   supported_encodings=['json'], server_listener=listener)
    channel = Channel('/fish/odom', schema=Schema(name='x', encoding='jsonschema', data=b'{}'),
                      message_encoding='json', context=context)
    lines: list[str] = []
    front = Front('127.0.0.1', 0, server.port, DEFAULT_ORIGINS, lines.append)
    try:
        yield {'front': front, 'server': server, 'channel': channel, 'lines': lines,
               'listener': listener, 'url': f'ws://127.0.0.1:{front.port}'}
    finally:
        front.stop()
        server.stop()


@pytest.mark.parametrize('origin', [None, 'https://app.foxglove.dev', 'http://localhost:5173'])
def test_the_foxglove_app_and_pages_of_this_machine_are_relayed(served: dict[str, Any],
                                                                origin: str | None) -> None:
    with FoxgloveClient(served['url'], origin=origin, connect_timeout_s=10) as client:
        assert client.ws.subprotocol == SUBPROTOCOL  # the SDK's choice, passed on
        client.until(lambda: '/fish/odom' in client.channels, 10, 'the channel')
        client.subscribe('/fish/odom')
        end = time.monotonic() + 10
        while not client.received('/fish/odom') and time.monotonic() < end:
            served['channel'].log(json.dumps({'x': 1}).encode())
            client.pump(0.1)
        assert client.received('/fish/odom')[0][1] == b'{"x": 1}'
        # the front's key first, then what the client advertises, as one connection of the SDK
        client.advertise('/fish/waypoints', 'nav_msgs/msg/Path')
        listener = served['listener']

        def mine() -> list[tuple[int, str]]:
            with listener.lock:
                return [a for a in listener.advertised
                        if a[1] == '/fish/waypoints' or a[1].startswith(KEY_TOPIC_PREFIX)]
        client.until(lambda: mine()[-1:] and mine()[-1][1] == '/fish/waypoints', 10, 'advert')
        key, own = mine()[-2:]
        assert key == (own[0], served['front'].key_topic)


@pytest.mark.parametrize(('origin', 'host', 'says'), [
    ('http://evil.example.com', None, "Origin 'http://evil.example.com' is not in"),
    ('https://app.foxglove.dev.evil.example', None, 'is not in allowed_origins'),
    ('null', None, "Origin 'null'"),  # a sandboxed page or a file
    (None, 'evil.example.com', "Host 'evil.example.com:"),  # DNS rebinding
    (None, '127.0.0.2', "Host '127.0.0.2:"),
])
def test_a_foreign_page_or_host_is_refused_before_the_handshake(
        served: dict[str, Any], origin: str | None, host: str | None, says: str) -> None:
    before = len(served['lines'])
    with pytest.raises(InvalidStatus) as refused:
        FoxgloveClient(served['url'], origin=origin, host=host, connect_timeout_s=10)
    assert refused.value.response.status_code == 403
    new = served['lines'][before:]
    assert len(new) == 1 and 'live view: refused a connection from 127.0.0.1:' in new[0], new
    assert says in new[0], new
    assert served['front'].refused >= 1


def _raw_handshake(port: int, headers: list[tuple[str, str]], upgrade: bool = True) -> int:
    """The HTTP status the front answers a request of these headers with."""
    import http.client

    conn = http.client.HTTPConnection('127.0.0.1', port, timeout=10)
    conn.putrequest('GET', '/', skip_host=True)
    for name, value in headers:
        conn.putheader(name, value)
    if upgrade:
        for name, value in (('Upgrade', 'websocket'), ('Connection', 'Upgrade'),
                            ('Sec-WebSocket-Key', 'dGhlIHNhbXBsZSBub25jZQ=='),
                            ('Sec-WebSocket-Version', '13'),
                            ('Sec-WebSocket-Protocol', SUBPROTOCOL)):
            conn.putheader(name, value)
    conn.endheaders()
    status = conn.getresponse().status
    conn.close()
    return status


def test_a_request_with_two_hosts_or_origins_or_garbage_is_refused_not_a_500(
        served: dict[str, Any]) -> None:
    port = served['front'].port
    here = f'127.0.0.1:{port}'
    for headers, says in (
            ([('Host', here), ('Host', 'evil.example.com')], '2 Host headers'),
            ([], '0 Host headers'),
            ([('Host', here), ('Origin', 'https://app.foxglove.dev'),
              ('Origin', 'http://evil.example.com')], '2 Origin headers'),
            ([('Host', here), ('Origin', 'http://[')], "Origin 'http://['")):
        before = len(served['lines'])
        assert _raw_handshake(port, headers) == 403, headers
        new = served['lines'][before:]
        assert len(new) == 1 and says in new[0], (headers, new)


def test_a_plain_http_request_opens_no_connection_to_the_sdk(served: dict[str, Any]) -> None:
    """Any page may send a GET without an Origin (an image): it gets an error and costs the
    SDK nothing (the front connects there only once a handshake is complete)."""
    import psutil

    port, sdk = served['front'].port, served['server'].port

    def to_sdk() -> int:
        return sum(1 for c in psutil.Process().net_connections('tcp')
                   if c.raddr and c.raddr.port == sdk and c.status == psutil.CONN_ESTABLISHED)
    before = to_sdk()
    for _ in range(20):
        assert _raw_handshake(port, [('Host', f'127.0.0.1:{port}')], upgrade=False) == 426
    time.sleep(0.2)
    assert to_sdk() == before
    with FoxgloveClient(served['url'], connect_timeout_s=10) as client:
        client.until(lambda: '/fish/odom' in client.channels, 10, 'the channel')
        assert to_sdk() == before + 1  # (and a real client does get one)


def test_a_front_on_a_taken_port_or_no_host_is_an_error_naming_it(
        served: dict[str, Any]) -> None:
    with pytest.raises(FrontError, match='in use'):
        Front('127.0.0.1', served['front'].port, served['server'].port, (), print)
    with pytest.raises(FrontError, match='empty host'):
        Front(' ', 0, served['server'].port, (), print)


def test_a_front_on_every_ipv6_address_takes_ipv4_clients_too(served: dict[str, Any]) -> None:
    front = Front('::', 0, served['server'].port, DEFAULT_ORIGINS, served['lines'].append)
    try:
        with FoxgloveClient(f'ws://127.0.0.1:{front.port}', connect_timeout_s=10) as client:
            client.until(lambda: '/fish/odom' in client.channels, 10, 'the channel over IPv4')
    finally:
        front.stop()


@pytest.mark.parametrize(('value', 'says'), [
    ('[app.foxglove.dev]', "'app.foxglove.dev' is no origin"),
    ('["https://localhost:99999"]', 'the port is a number'),
])
def test_a_malformed_allowed_origin_is_refused_at_start_up(value: str, says: str) -> None:
    """foxglove_bridge as its executable builds it, the parameter typed as ros2 param users
    type it: the start-up error names the parameter and the entry."""
    from graph_helpers import built_node

    from robosalmon_ros.runtime.parameters import StartupError

    with pytest.raises(StartupError) as refused, \
            built_node('foxglove_bridge', '-p', f'allowed_origins:={value}', '-p', 'port:=0'):
        pass
    assert str(refused.value).startswith('allowed_origins: ') and says in str(refused.value)
