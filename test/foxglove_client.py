"""A WebSocket client speaking Foxglove's protocol (subprotocol ``foxglove.sdk.v1``), as Foxglove
and Lichtblick do: server info, advertisements, subscriptions, message data, client publish and
service calls. CDR messages are decoded with rosbags from the schema the server advertised.
"""

import json
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Origin

SUBPROTOCOL = 'foxglove.sdk.v1'
OP_MESSAGE_DATA = 1
OP_TIME = 2
OP_SERVICE_RESPONSE = 3
OP_CLIENT_MESSAGE = 1
OP_SERVICE_REQUEST = 2


def free_port() -> int:
    """A TCP port free on 127.0.0.1 just now."""
    import socket

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def typestore_of(type_name: str, schema: str) -> Any:
    """A rosbags typestore of a ros2msg definition (the type, then ``MSG: pkg/Type``
    sections), nothing else in it: what the client knows comes from the server."""
    sections = schema.split('\n' + '=' * 80 + '\n')
    types: dict[str, Any] = {}
    types.update(get_types_from_msg(sections[0], type_name))
    for section in sections[1:]:
        header, _, text = section.partition('\n')
        name = header.removeprefix('MSG: ').strip()
        pkg, _, short = name.partition('/')
        types.update(get_types_from_msg(text, f'{pkg}/msg/{short}'))
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store


@dataclass
class FoxgloveClient:
    url: str
    ws: ClientConnection = field(init=False)
    info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # by topic
    services: dict[str, dict[str, Any]] = field(default_factory=dict)  # by name
    statuses: list[dict[str, Any]] = field(default_factory=list)
    messages: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)  # by sub id
    responses: dict[int, bytes] = field(default_factory=dict)  # by call id
    failures: dict[int, str] = field(default_factory=dict)
    times: list[int] = field(default_factory=list)
    subscriptions: dict[int, str] = field(default_factory=dict)  # sub id -> topic
    next_id: int = 1

    connect_timeout_s: float = 30.0
    # the Origin header a browser would send (None: none, as tools send), and a Host name to
    # send instead of the URL's (the connection still goes to the URL's address)
    origin: str | None = None
    host: str | None = None

    def __post_init__(self) -> None:
        end = time.monotonic() + self.connect_timeout_s
        while True:  # the server may still be starting
            try:
                url, sock = self.url, None
                if self.host is not None:
                    parts = urlsplit(self.url)
                    sock = socket.create_connection((parts.hostname, parts.port), timeout=10)
                    url = f'{parts.scheme}://{self.host}:{parts.port}{parts.path}'
                self.ws = connect(url, sock=sock, subprotocols=[SUBPROTOCOL], max_size=None,
                                  open_timeout=10,
                                  origin=Origin(self.origin) if self.origin else None)
                return
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.2)

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> 'FoxgloveClient':
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def pump(self, seconds: float) -> None:
        """Read what the server sends for ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            self.take(frame)

    def until(self, done: Any, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > end:
                raise AssertionError(f'timed out waiting for {what}; statuses {self.statuses}')
            self.pump(0.05)

    def take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            op = msg.get('op')
            if op == 'serverInfo':
                self.info = msg
            elif op == 'advertise':
                for ch in msg['channels']:
                    self.channels[ch['topic']] = ch
            elif op == 'unadvertise':
                gone = set(msg['channelIds'])
                self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}
            elif op == 'advertiseServices':
                for svc in msg['services']:
                    self.services[svc['name']] = svc
            elif op == 'status':
                self.statuses.append(msg)
            elif op == 'serviceCallFailure':
                self.failures[msg['callId']] = msg['message']
            return
        op = frame[0]
        if op == OP_MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
            self.messages.setdefault(sub_id, []).append((log_time, bytes(frame[13:])))
        elif op == OP_TIME:
            self.times.append(struct.unpack_from('<Q', frame, 1)[0])
        elif op == OP_SERVICE_RESPONSE:
            _, call_id, n = struct.unpack_from('<III', frame, 1)
            self.responses[call_id] = bytes(frame[13 + n:])

    def subscribe(self, *topic_names: str) -> dict[str, int]:
        subs = []
        out = {}
        for name in topic_names:
            sub_id = self.next_id
            self.next_id += 1
            subs.append({'id': sub_id, 'channelId': self.channels[name]['id']})
            self.subscriptions[sub_id] = name
            out[name] = sub_id
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        return out

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        return [m for sub, name in self.subscriptions.items() if name == topic
                for m in self.messages.get(sub, [])]

    def decode(self, topic: str, data: bytes) -> Any:
        """A CDR message of ``topic``, decoded from the schema the server advertised."""
        ch = self.channels[topic]
        assert ch['encoding'] == 'cdr' and ch['schemaEncoding'] == 'ros2msg', ch
        store = typestore_of(ch['schemaName'], ch['schema'])
        return store.deserialize_cdr(data, ch['schemaName'])

    def advertise(self, topic: str, schema_name: str, encoding: str = 'cdr') -> int:
        channel_id = self.next_id
        self.next_id += 1
        self.ws.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': channel_id, 'topic': topic, 'encoding': encoding,
             'schemaName': schema_name}]}))
        return channel_id

    def publish(self, channel_id: int, data: bytes) -> None:
        self.ws.send(struct.pack('<BI', OP_CLIENT_MESSAGE, channel_id) + data)

    def call(self, service: str, payload: bytes, encoding: str = 'cdr') -> int:
        call_id = self.next_id
        self.next_id += 1
        svc = self.services[service]
        body = encoding.encode()
        self.ws.send(struct.pack('<BIII', OP_SERVICE_REQUEST, svc['id'], call_id, len(body))
                     + body + payload)
        return call_id

    def decode_protobuf(self, topic: str, data: bytes) -> Any:
        """A protobuf message (a Foxglove schema) of ``topic``, from the advertised
        FileDescriptorSet."""
        import base64

        ch = self.channels[topic]
        assert ch['encoding'] == 'protobuf' and ch['schemaEncoding'] == 'protobuf', ch
        return decode_protobuf(ch['schemaName'], base64.b64decode(ch['schema']), data)


def decode_protobuf(schema_name: str, descriptor_set: bytes, data: bytes) -> Any:
    """A protobuf message from its serialized FileDescriptorSet (what a Foxglove channel
    advertises, base64-decoded)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    pending = list(files.file)
    while pending:  # each file after the files it imports
        done = {f.name for f in files.file} - {f.name for f in pending}
        ready = [f for f in pending if set(f.dependency) <= done]
        assert ready, 'the schema imports a file it does not hold'
        for f in ready:
            pool.Add(f)
            pending.remove(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString(data)
