"""The live view's front door: a WebSocket server of its own (``websockets``) before the
Foxglove SDK's, which has no hook into its handshake.

A browser lets any web page open a WebSocket to ``ws://127.0.0.1:8765``: without a check, a page
in the operator's browser could steer the fish (cross-site WebSocket hijacking), and a name that
a page's DNS points at 127.0.0.1 could reach it too (DNS rebinding). So, before the handshake
completes:

* the ``Host`` header must name the bound address: for a loopback bind ``127.0.0.1``,
  ``localhost`` or ``[::1]``; for a wildcard bind (``0.0.0.0``, ``::``) one of this machine's
  addresses or names; else the address itself; any port;
* an ``Origin``, when one is sent (browsers always send it; tools such as this project's tests
  do not), must match the ``allowed_origins`` parameter: ``scheme://host`` or
  ``scheme://host:port``, where a port ``*`` is any port or none;

and everything else (several Host or Origin headers, one that does not parse) is answered 403
with one log line (repeats within a second are counted into the next line). An accepted client
is relayed frame by frame to the SDK's server, which listens on 127.0.0.1 at a port of its own:
the front answers the handshake with the SDK's subprotocol (``foxglove.sdk.v1``) when the
client offers it, and only once the handshake is complete opens one connection there for the
client (a plain HTTP request, which any page can send without an Origin, opens none). Its first
frame there is an advertisement of the channel ``/_front/<key>``, a random key of this process:
the bridge takes client publishes and service calls only from connections that showed it
(:meth:`Front.key_topic`), so a page that found the SDK's own port can read the view but not
steer the fish. Back-pressure is the SDK's: a relay that cannot send to a slow client stops
reading from the SDK (at most FRAME_QUEUE frames ahead), whose queue for that connection then
drops its oldest data. A client that went away without closing is found by a ping every
PING_INTERVAL_S.
"""

import asyncio
import contextlib
import http
import ipaddress
import json
import logging
import secrets
import socket
import threading
from collections.abc import Callable, Sequence
from typing import Any
from urllib.parse import urlsplit

from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response
from websockets.typing import Subprotocol

from robosalmon_ros.core.errors import RoboSalmonError

# the largest frame a client may send: the SDK's own limit, which it would apply behind us
FRAME_MAX_BYTES = 16 << 20
KEY_TOPIC_PREFIX = '/_front/'
# the client channel id of the key's advertisement (withdrawn at once, before the client's own)
KEY_CHANNEL_ID = 0xFFFFFFFF
START_TIMEOUT_S = 10.0
BACKEND_OPEN_TIMEOUT_S = 10.0
LOOPBACK_NAMES = frozenset({'127.0.0.1', 'localhost', '[::1]'})
# what foxglove-sdk 0.30's server speaks (it refuses the older foxglove.websocket.v1)
SUBPROTOCOLS = (Subprotocol('foxglove.sdk.v1'),)
# frames read ahead of what the other side takes (each at most FRAME_MAX_BYTES)
FRAME_QUEUE = 2
PING_INTERVAL_S = 20.0
CLOSE_TIMEOUT_S = 2.0
# Origins of no web page, allowed only when listed as such: a desktop app's page (file://) or
# a sandboxed one sends them
OPAQUE_ORIGINS = ('null', 'file://')
DEFAULT_PORTS = {'http': 80, 'https': 443}


class FrontError(RoboSalmonError):
    """The front cannot listen where it was asked to (the port taken, an address not ours)."""


def host_name(header: str) -> str | None:
    """The name of a Host header without its port (``[::1]`` keeps its brackets), lower case;
    None when it is no host."""
    text = header.strip().lower()
    if not text:
        return None
    if text.startswith('['):
        end = text.find(']')
        rest = text[end + 1:]
        if end < 0 or (rest and not (rest.startswith(':') and rest[1:].isdigit())):
            return None
        return text[:end + 1]
    name, _, port = text.partition(':')
    if port and not port.isdigit():
        return None
    return name or None


def _bracketed(address: str) -> str:
    return f'[{address}]' if ':' in address else address


def is_local_address(name: str) -> bool:
    """Whether a Host name is an address of this machine (one a socket can bind to)."""
    try:
        address = ipaddress.ip_address(name.strip('[]'))
    except ValueError:
        return False
    family = socket.AF_INET6 if address.version == 6 else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((str(address), 0))
    except OSError:
        return False
    return True


class HostCheck:
    """Which Host names a client of a server bound to ``bind`` may use."""

    def __init__(self, bind: str) -> None:
        text = bind.strip().lower()
        self.wildcard = False
        try:
            address = ipaddress.ip_address(text.strip('[]'))
        except ValueError:  # a name: itself (and, for localhost, the loopback names)
            self.names = LOOPBACK_NAMES if text == 'localhost' else frozenset({text})
            return
        if address.is_unspecified:  # every address of the machine, and its names
            self.wildcard = True
            self.names = LOOPBACK_NAMES | {
                n.lower() for n in (socket.gethostname(), socket.getfqdn()) if n}
        elif address.is_loopback:
            self.names = LOOPBACK_NAMES | {_bracketed(str(address))}
        else:
            self.names = frozenset({_bracketed(str(address))})

    def __call__(self, name: str) -> bool:
        return name in self.names or (self.wildcard and is_local_address(name))


def origin_problem(pattern: str) -> str | None:
    """Why an allowed_origins entry matches nothing (None: it is one)."""
    if pattern.strip().lower() in OPAQUE_ORIGINS:
        return None
    try:
        parts = urlsplit(pattern)
    except ValueError:
        parts = urlsplit('')
    if parts.scheme not in ('http', 'https') or not parts.hostname or parts.path or \
            parts.query or parts.fragment or parts.username or parts.password or \
            '*' in parts.hostname:
        return (f'{pattern!r} is no origin (scheme://host or scheme://host:port, port * any; '
                f'or one of {", ".join(OPAQUE_ORIGINS)})')
    port = parts.netloc.rpartition(':')[2] if parts.netloc.rfind(':') > parts.netloc.rfind(']') \
        else ''
    if port not in ('', '*') and not (port.isdigit() and 0 < int(port) < 65536):
        return f'{pattern!r}: the port is a number 1-65535 or *'
    return None


def _port_of(parts: Any) -> int | None:
    """A URL's port, None for its scheme's default (a browser leaves that out)."""
    port = parts.port
    return None if port == DEFAULT_PORTS.get(parts.scheme) else port


def origin_allowed(origin: str, patterns: Sequence[str]) -> bool:
    """Whether an Origin header matches one of ``patterns`` (checked by origin_problem)."""
    text = origin.strip().lower()
    if text in OPAQUE_ORIGINS:
        return any(p.strip().lower() == text for p in patterns)
    try:
        sent = urlsplit(text)
        sent_port = _port_of(sent)
    except ValueError:
        return False
    if sent.scheme not in ('http', 'https') or not sent.hostname or sent.path or sent.query:
        return False
    for pattern in patterns:
        try:
            want = urlsplit(pattern.strip().lower())
            if want.scheme != sent.scheme or want.hostname != sent.hostname:
                continue
            if want.netloc.endswith(':*') or _port_of(want) == sent_port:
                return True
        except ValueError:
            continue
    return False


class Front:
    """The front server, on an asyncio loop of its own thread.

    ``log(text)`` is called (from that thread) with each refusal and each dropped client.
    """

    def __init__(self, host: str, port: int, backend_port: int,
                 allowed_origins: Sequence[str], log: Callable[[str], None]) -> None:
        if not host.strip():
            raise FrontError('an empty host names no address to listen on')
        self.host = host
        self.host_allowed = HostCheck(host)
        self.origins = tuple(allowed_origins)
        self.backend_url = f'ws://127.0.0.1:{backend_port}'
        self.log = log
        self.key = secrets.token_hex(16)
        self.refused = 0
        self.loop = asyncio.new_event_loop()
        self.server: Server | None = None
        self.backends: set[ClientConnection] = set()  # the open SDK connections (one loop)
        self.port = 0
        self.stopped = False
        started = threading.Event()
        failure: list[BaseException] = []
        self.thread = threading.Thread(target=self._run, args=(port, started, failure),
                                       name='live-front', daemon=True)
        self.thread.start()
        if not started.wait(START_TIMEOUT_S):
            self.stop()
            raise FrontError(f'the front did not start within {START_TIMEOUT_S:g} s')
        if failure:
            self.thread.join(START_TIMEOUT_S)
            exc = failure[0]
            raise FrontError(exc.strerror if isinstance(exc, OSError) and exc.strerror
                             else str(exc)) from None

    @property
    def key_topic(self) -> str:
        """The topic a connection through the front advertises first."""
        return KEY_TOPIC_PREFIX + self.key

    # ---- the loop's thread ----------------------------------------------------------------
    def _run(self, port: int, started: threading.Event, failure: list[BaseException]) -> None:
        asyncio.set_event_loop(self.loop)

        async def listen() -> Server:
            options: dict[str, Any] = {
                'process_request': self._check, 'select_subprotocol': _subprotocol,
                'max_size': FRAME_MAX_BYTES, 'max_queue': FRAME_QUEUE, 'compression': None,
                'ping_interval': PING_INTERVAL_S, 'ping_timeout': PING_INTERVAL_S,
                'close_timeout': CLOSE_TIMEOUT_S, 'logger': _QUIET}
            sock = _dual_stack_socket(port) if self.host.strip('[] ') == '::' else None
            if sock is not None:
                return await serve(self._relay, sock=sock, **options)
            # (localhost: its first address alone; two would get two ports with port 0)
            host = '127.0.0.1' if self.host.strip().lower() == 'localhost' else self.host
            return await serve(self._relay, host, port, **options)
        try:
            self.server = self.loop.run_until_complete(listen())
        except Exception as exc:  # (OSError: taken, not ours; OverflowError, ValueError: a port)
            failure.append(exc)
            started.set()
            self.loop.close()
            return
        self.port = int(self.server.sockets[0].getsockname()[1]) if self.server.sockets else 0
        started.set()
        try:
            self.loop.run_forever()
        finally:
            with contextlib.suppress(RuntimeError):
                self.loop.run_until_complete(self.loop.shutdown_asyncgens())
            self.loop.close()

    def _refuse(self, connection: ServerConnection, why: str) -> Response:
        self.refused += 1
        self.log(f'live view: refused a connection from {_peer(connection)}: {why}')
        return connection.respond(http.HTTPStatus.FORBIDDEN, f'{why}\n')

    def _check(self, connection: ServerConnection, request: Request) -> Response | None:
        try:
            why = self._refusal(request)
        except Exception as exc:  # (a header no parser takes: refused, never a 500)
            why = f'a malformed handshake ({type(exc).__name__}: {exc})'
        return None if why is None else self._refuse(connection, why)

    def _refusal(self, request: Request) -> str | None:
        hosts = request.headers.get_all('Host')
        if len(hosts) != 1:
            return f'{len(hosts)} Host headers (one names the server)'
        name = host_name(hosts[0])
        if name is None or not self.host_allowed(name):
            return f'Host {hosts[0]!r} does not name this server'
        origins = request.headers.get_all('Origin')
        if len(origins) > 1:
            return f'{len(origins)} Origin headers'
        if origins and not origin_allowed(origins[0], self.origins):
            return f'Origin {origins[0]!r} is not in allowed_origins'
        return None

    async def _relay(self, client: ServerConnection) -> None:
        """Relay a client whose handshake is complete: only now the SDK sees a connection."""
        try:
            backend = await connect(
                self.backend_url, subprotocols=[client.subprotocol] if client.subprotocol
                else None, max_size=None, max_queue=FRAME_QUEUE, compression=None,
                ping_interval=None, open_timeout=BACKEND_OPEN_TIMEOUT_S,
                close_timeout=CLOSE_TIMEOUT_S)
        except Exception as exc:  # (OSError, InvalidHandshake, TimeoutError)
            self.log(f'live view: client {_peer(client)}: the viewer server did not take its '
                     f'connection ({exc})')
            await client.close(1011, 'the server is not ready')
            return
        self.backends.add(backend)
        try:
            await backend.send(json.dumps({'op': 'advertise', 'channels': [{
                'id': KEY_CHANNEL_ID, 'topic': self.key_topic, 'encoding': 'json',
                'schemaName': 'robosalmon/front'}]}))
            await backend.send(json.dumps({'op': 'unadvertise',
                                           'channelIds': [KEY_CHANNEL_ID]}))
            up = asyncio.ensure_future(_pump(client, backend))
            down = asyncio.ensure_future(_pump(backend, client))
            _, pending = await asyncio.wait({up, down},
                                            return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
            sent = client.protocol.close_sent
            if sent is not None and sent.code == 1009:  # (websockets: a message too big)
                self.log(f'live view: client {_peer(client)}: Message too long (over '
                         f'{FRAME_MAX_BYTES >> 20} MiB): dropped')
        except ConnectionClosed:
            pass
        except Exception as exc:  # (websockets' own line is off: say it here)
            self.log(f'live view: client {_peer(client)}: the relay failed: {exc!r}')
        finally:
            self.backends.discard(backend)
            await backend.close()

    # ---- the caller's thread -------------------------------------------------------------
    def stop(self) -> None:
        """Close every connection and the server; the thread ends."""
        if self.stopped:
            return
        self.stopped = True

        async def close() -> None:
            if self.server is not None:
                self.server.close()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self.server.wait_closed(), 2 * CLOSE_TIMEOUT_S)
            for backend in list(self.backends):  # (a relay still stuck on its client)
                backend.transport.abort()
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            self.loop.stop()

        if self.loop.is_running():
            asyncio.run_coroutine_threadsafe(close(), self.loop)
        self.thread.join(10.0)


def _subprotocol(_connection: ServerConnection, offered: Sequence[Subprotocol]
                 ) -> Subprotocol | None:
    """The SDK's subprotocol when the client offers it (else none: the SDK will refuse)."""
    return next((p for p in offered if p in SUBPROTOCOLS), None)


def _dual_stack_socket(port: int) -> socket.socket:
    """A listening socket on :: that takes IPv4 too (asyncio's own is IPv6 only)."""
    sock = socket.socket(socket.AF_INET6, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 0)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(('::', port))
        sock.listen(100)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


async def _pump(source: Any, sink: Any) -> None:
    """Every frame of ``source`` to ``sink``, text as text and binary as binary."""
    with contextlib.suppress(ConnectionClosed):
        async for frame in source:
            await sink.send(frame)


def _peer(connection: ServerConnection) -> str:
    address = connection.remote_address
    if not address:
        return '?'
    return f'{_bracketed(str(address[0]))}:{address[1]}'


# websockets' own lines (a handshake that failed, a connection reset) would repeat what the
# front says once, or say nothing a user can act on
_QUIET = logging.getLogger('robosalmon_ros.live.front.websockets')
_QUIET.disabled = True
