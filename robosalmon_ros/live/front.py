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

and everything else is answered 403 with one log line (repeats within a second are counted into
the next line). An accepted client is relayed frame by frame to the SDK's server, which listens
on 127.0.0.1 at a port of its own: the front opens one connection there per client, with the
subprotocols the client offered, and answers the client with the one the SDK chose. Its first
frame there is an advertisement of the channel ``/_front/<key>``, a random key of this process:
the bridge takes client publishes and service calls only from connections that showed it
(:meth:`Front.key_topic`), so a page that found the SDK's own port can read the view but not
steer the fish. Back-pressure is the SDK's: a relay that cannot send to a slow client stops
reading from the SDK, whose queue for that connection then drops its oldest data.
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
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.http11 import Request, Response
from websockets.typing import Subprotocol

# the largest frame a client may send: the SDK's own limit, which it would apply behind us
FRAME_MAX_BYTES = 16 << 20
KEY_TOPIC_PREFIX = '/_front/'
# the client channel id of the key's advertisement (withdrawn at once, before the client's own)
KEY_CHANNEL_ID = 0xFFFFFFFF
START_TIMEOUT_S = 10.0
BACKEND_OPEN_TIMEOUT_S = 10.0
LOOPBACK_NAMES = frozenset({'127.0.0.1', 'localhost', '[::1]'})


class FrontError(RuntimeError):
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
    parts = urlsplit(pattern)
    if parts.scheme not in ('http', 'https') or not parts.hostname or parts.path or \
            parts.query or parts.fragment or parts.username or parts.password:
        return f'{pattern!r} is no origin (scheme://host or scheme://host:port, port * any)'
    port = parts.netloc.rpartition(':')[2] if parts.netloc.rfind(':') > parts.netloc.rfind(']') \
        else ''
    if port not in ('', '*') and not (port.isdigit() and 0 < int(port) < 65536):
        return f'{pattern!r}: the port is a number 1-65535 or *'
    return None


def origin_allowed(origin: str, patterns: Sequence[str]) -> bool:
    """Whether an Origin header matches one of ``patterns`` (checked by origin_problem)."""
    sent = urlsplit(origin.strip().lower())
    try:
        sent_port = sent.port
    except ValueError:
        return False
    if sent.scheme not in ('http', 'https') or not sent.hostname or sent.path or sent.query:
        return False
    for pattern in patterns:
        want = urlsplit(pattern.strip().lower())
        if want.scheme != sent.scheme or want.hostname != sent.hostname:
            continue
        if want.netloc.endswith(':*') or want.port == sent_port:
            return True
    return False


class Front:
    """The front server, on an asyncio loop of its own thread.

    ``log(text)`` is called (from that thread) with each refusal and each dropped client.
    """

    def __init__(self, host: str, port: int, backend_port: int,
                 allowed_origins: Sequence[str], log: Callable[[str], None]) -> None:
        self.host = host
        self.host_allowed = HostCheck(host)
        self.origins = tuple(allowed_origins)
        self.backend_url = f'ws://127.0.0.1:{backend_port}'
        self.log = log
        self.key = secrets.token_hex(16)
        self.refused = 0
        self.loop = asyncio.new_event_loop()
        self.server: Server | None = None
        # the SDK connection _check opened for a client, until _relay takes it (one loop)
        self.backends: dict[ServerConnection, ClientConnection] = {}
        self.closing: set[asyncio.Future[None]] = set()  # (held until done)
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
            return await serve(
                self._relay, self.host, port, process_request=self._check,
                select_subprotocol=self._subprotocol, max_size=FRAME_MAX_BYTES,
                compression=None, ping_interval=None, logger=_QUIET)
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

    async def _check(self, connection: ServerConnection, request: Request) -> Response | None:
        host = request.headers.get('Host')
        name = host_name(host) if host is not None else None
        if name is None or not self.host_allowed(name):
            return self._refuse(connection, f'Host {host!r} does not name this server')
        origin = request.headers.get('Origin')
        if origin is not None and not origin_allowed(origin, self.origins):
            return self._refuse(connection, f'Origin {origin!r} is not in allowed_origins')
        offered = [Subprotocol(p.strip())
                   for value in request.headers.get_all('Sec-WebSocket-Protocol')
                   for p in value.split(',') if p.strip()]
        try:
            backend = await connect(self.backend_url, subprotocols=offered or None,
                                    max_size=None, compression=None, ping_interval=None,
                                    open_timeout=BACKEND_OPEN_TIMEOUT_S)
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as exc:
            self.log(f'live view: the viewer server did not take a connection: {exc}')
            return connection.respond(http.HTTPStatus.BAD_GATEWAY, 'the server is not ready\n')
        self.backends[connection] = backend
        # a handshake that fails from here on never reaches _relay: its SDK connection goes
        self.loop.call_later(BACKEND_OPEN_TIMEOUT_S, self._unclaimed, connection)
        return None

    def _unclaimed(self, connection: ServerConnection) -> None:
        backend = self.backends.pop(connection, None)
        if backend is not None:
            self.closing.add(task := asyncio.ensure_future(backend.close()))
            task.add_done_callback(self.closing.discard)

    def _subprotocol(self, connection: ServerConnection, offered: Sequence[str]) -> Any:
        backend = self.backends.get(connection)
        return backend.subprotocol if backend is not None else None

    async def _relay(self, client: ServerConnection) -> None:
        backend = self.backends.pop(client, None)
        if backend is None:
            return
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
            if sent is not None and sent.code == 1009:  # (websockets: a frame over max_size)
                self.log(f'live view: client {_peer(client)}: Message too long (a frame over '
                         f'{FRAME_MAX_BYTES >> 20} MiB): dropped')
        except ConnectionClosed:
            pass
        finally:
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
                    await asyncio.wait_for(self.server.wait_closed(), 5.0)
            self.loop.stop()

        if self.loop.is_running():
            asyncio.run_coroutine_threadsafe(close(), self.loop)
        self.thread.join(10.0)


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
