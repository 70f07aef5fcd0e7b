"""The live view: a Foxglove WebSocket server (foxglove-sdk, subprotocol ``foxglove.sdk.v1``)
on the ROS graph of one or more vehicles.

* Every topic of the namespaces shown, and ``/diagnostics``, is a channel under its fully
  qualified ROS name with its ``ros2msg`` schema; topics that appear later are picked up every
  ``discovery_period_s``. The bridge subscribes to a topic only while a client subscribes to
  its channel, raw, and forwards the CDR bytes as they are.
* A lock-step graph runs many times faster than real time: a stream channel sends the latest
  message at most ``max_rate_hz`` a second (wall time). The bridge's own subscriptions are
  best effort and keep-last, so a viewer never holds a lock-step writer (a reliable keep-all
  reader that falls behind would). ``/diagnostics`` (one node's status per message) and the
  latched topics go out as they come.
* ``<ns>/transforms`` and ``<ns>/scene`` (live/scene.py), from ``odom``, ``tail/state`` and
  ``waypoints``, while a client subscribes to them.
* Client publish: ``<ns>/waypoints`` only (``nav_msgs/msg/Path``, CDR), republished on the ROS
  topic; guidance judges the path as any other. Anything else a client advertises or sends is
  refused with a log line (a refusal repeated within REFUSAL_REPEAT_S is counted into the next)
  and a status to the clients; a client's channels beyond CLIENT_CHANNELS_MAX are ignored. A
  service ``<ns>/sim/start`` calls the plant's.
* Clients connect to the front (live/front.py), which checks their ``Host`` and ``Origin``
  before the handshake and relays them to the SDK's server on a loopback port of its own.
  Publishes, advertisements, subscriptions and service calls count only from connections that
  came through the front (they show its key first); others may read what is sent anyway.

The server's callbacks come on its own threads; they only queue work, which :meth:`pump` (a
timer on the node's executor, at ``max_rate_hz``) does, so every ROS call stays on one thread.
The SDK itself drops a client whose frame exceeds 16 MiB, answers a malformed message with an
error status (the client stays), and drops the oldest data for a client that reads too slowly.
"""

import contextlib
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import foxglove
from foxglove import Channel, Schema
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.websocket import (
    Capability,
    MessageSchema,
    ServerListener,
    Service,
    ServiceRequest,
    ServiceSchema,
    StatusLevel,
)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from robosalmon_ros.bag.msgdef import MessageDefinitionError, message_definition, msg_text
from robosalmon_ros.core.errors import GuidanceError
from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.interface import topics, wire
from robosalmon_ros.interface.messages import waypoints_from_path
from robosalmon_ros.interface.view import ViewState
from robosalmon_ros.live.front import Front, FrontError
from robosalmon_ros.live.scene import scene, transforms
from robosalmon_ros.runtime.ticks import steady_clock

SERVICE_TIMEOUT_S = 5.0
SERVICE_WAIT_S = 3.0  # a sim/start call waits this long for the plant's service to appear
TOLD_MAX = 10_000
# connections through the front remembered, the least lately active forgotten first (a client
# id is never used again, and the SDK says nothing when one leaves)
TRUSTED_MAX = 10_000
# channels one client may have advertised at once (a viewer advertises a handful): beyond, a
# channel is ignored (200,000 refused advertisements made a 35 MB log and a 306 MiB bridge)
CLIENT_CHANNELS_MAX = 32
# a refusal said again within this many seconds is counted, and the count said once it is over
REFUSAL_REPEAT_S = 1.0
PATH_TYPES = ('nav_msgs/msg/Path', 'nav_msgs/Path')
# a viewer's reader: never holds a writer, keeps only what it would send next
VIEWER_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST,
                        depth=1)
# as the latched topics offer it (a volatile reader would miss the one sample)
LATCHED_READER_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                history=HistoryPolicy.KEEP_LAST, depth=1)
EXCLUDED = ('/parameter_events', '/rosout')


def _unused(_data: bytes) -> None:
    """The callback of a subscription that is taken from, never spun."""


def latest(subscription: Any) -> bytes | None:
    """The newest message a polled subscription holds (its reader keeps the last one), or
    None when nothing came since the last take."""
    data = None
    with subscription.handle:
        while (taken := subscription.handle.take_message(subscription.msg_type, True)
               ) is not None:
            data = taken[0]
    return data


def reader_qos(name: str) -> QoSProfile:
    """The QoS the bridge reads a topic with (see the module docstring)."""
    topic = topics.registry_topic(name)
    if topic is not None and topic.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return LATCHED_READER_QOS
    if topic is topics.DIAGNOSTICS:
        return topics.DIAGNOSTICS_QOS  # (keep-last writers: a reliable reader holds none)
    return VIEWER_QOS


def throttled(name: str) -> bool:
    """Whether a channel sends only its latest message at the bridge's rate."""
    topic = topics.registry_topic(name)
    return not (topic is topics.DIAGNOSTICS or (
        topic is not None and topic.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL))


def shown(name: str, namespaces: tuple[str, ...]) -> bool:
    """Whether a topic is a channel: in one of the namespaces (not hidden), or /diagnostics."""
    if name == topics.DIAGNOSTICS.name:
        return True
    if name in EXCLUDED or any(part.startswith('_') for part in name.split('/')):
        return False
    return any(name.startswith(ns.rstrip('/') + '/') for ns in namespaces)


def srv_schemas(type_name: str) -> tuple[str, str]:
    """The request and response ``ros2msg`` texts of a service (``pkg/srv/Name``)."""
    text = msg_text(type_name)
    request, _, response = text.partition('\n---')
    return request.strip(), response.strip()


@dataclass
class ForwardedTopic:
    """A ROS topic shown as a channel."""

    name: str
    type_name: str
    channel: Channel
    throttled: bool
    clients: set[int] = field(default_factory=set)
    subscription: Any = None
    sent_at: float = -math.inf


@dataclass
class VehicleChannels:
    """The transforms and scene of one vehicle (namespace), and what they are drawn from."""

    namespace: str
    transforms: Any
    scene: Any
    view: ViewState
    clients: set[tuple[int, int]] = field(default_factory=set)  # (client, channel id)
    tail_joints: tuple[float, ...] | None = None
    subscriptions: list[Any] = field(default_factory=list)  # odom, tail/state (taken)
    path_subscription: Any = None
    scene_sent_at: float = -math.inf


@dataclass(frozen=True)
class ClientTopic:
    """A channel a client advertised."""

    topic: str
    encoding: str
    schema_name: str
    accepted: str  # the namespace whose waypoints it commands, or '' (refused)
    reason: str  # why it is refused


class RefusalLog:
    """Refusals said at most once every REFUSAL_REPEAT_S; those in between are counted and
    the count said with the next one (or by ``flush``, from the bridge's pump)."""

    def __init__(self, say: Callable[[str], object], clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.say = say
        self.clock = clock
        self.said_at = -math.inf
        self.held = 0
        self.last = ''

    def note(self, message: str) -> None:
        if self.clock() - self.said_at < REFUSAL_REPEAT_S:
            self.held += 1
            self.last = message
            return
        self.flush(force=True)
        self.say(message)
        self.said_at = self.clock()

    def flush(self, force: bool = False) -> None:
        if self.held and (force or self.clock() - self.said_at >= REFUSAL_REPEAT_S):
            self.say(f'{self.held} more refused in {REFUSAL_REPEAT_S:g} s (the last: '
                     f'{self.last})')
            self.held = 0
            self.said_at = self.clock()


class LiveBridge:
    """The server and its ROS side (see the module docstring)."""

    def __init__(self, node: Node, host: str, port: int, namespaces: tuple[str, ...],
                 max_rate_hz: float, discovery_period_s: float, acceptance_radius_m: float,
                 log: Callable[[str], None], warn: Callable[[str], None],
                 allowed_origins: Sequence[str] = ()) -> None:
        self.node = node
        self.namespaces = namespaces
        self.period_s = 1.0 / max_rate_hz
        self.log, self.warn = log, warn
        self.vehicle = VehicleParams()
        self.lock = threading.Lock()  # what the server's threads note for pump()
        self.watchers: dict[int, set[int]] = {}  # channel id -> the clients subscribed
        self.changed_channels: set[int] = set()
        self.paths: dict[tuple[int, int], bytes] = {}  # (client, channel) -> its last message
        self.trusted: dict[int, None] = {}  # client ids that came through the front (ordered)
        # sim/start calls: (namespace, answer, done, give up at); the SDK bounds them
        self.calls: queue.SimpleQueue[tuple[str, list[bytes | str], threading.Event, float]] = (
            queue.SimpleQueue())
        self.waiting_calls: list[tuple[str, list[bytes | str], threading.Event, float]] = []
        # the stream topics are read here, a node no executor spins: the bridge takes the
        # latest message at its rate instead of running a callback for every one
        self.reader = Node(f'{node.get_name()}_reader', namespace=node.get_namespace(),
                           context=node.context, start_parameter_services=False,
                           enable_rosout=False)
        self.context = foxglove.Context()
        self.forwarded: dict[str, ForwardedTopic] = {}
        self.by_channel: dict[int, ForwardedTopic] = {}
        self.unshown: set[str] = set()  # topics whose type has no definition here
        self.client_topics: dict[tuple[int, int], ClientTopic] = {}
        self.channels_of: dict[int, int] = {}  # client id -> its channels in client_topics
        self.over_limit: set[int] = set()  # clients told they advertised too many channels
        self.refused = 0
        self.told: set[tuple[int, int]] = set()  # client channels told they are refused
        self.refusals = RefusalLog(lambda text: self.log(text))
        self.path_pubs: dict[str, Any] = {}
        # made now: a client made at the first call has not discovered the service yet
        self.start_clients: dict[str, Any] = {ns: node.create_client(topics.SIM_START.srv_type,
            topics.qualified(ns, topics.SIM_START.name)) for ns in namespaces}
        self.vehicles: dict[int, VehicleChannels] = {}  # by its transforms' and scene's ids
        self.vehicle_list: list[VehicleChannels] = []
        for ns in namespaces:
            vehicle = VehicleChannels(
                ns, FrameTransformsChannel(topics.qualified(ns, topics.TRANSFORMS.name),
                                           context=self.context),
                SceneUpdateChannel(topics.qualified(ns, topics.SCENE.name),
                                   context=self.context),
                ViewState(acceptance_radius_m))
            self.vehicles[vehicle.transforms.id()] = vehicle
            self.vehicles[vehicle.scene.id()] = vehicle
            self.vehicle_list.append(vehicle)
        request, response = srv_schemas(topics.SIM_START.type_name)
        schema = ServiceSchema(
            topics.SIM_START.type_name,
            request=MessageSchema(encoding='cdr', schema=Schema(
                name=f'{topics.SIM_START.type_name}_Request', encoding='ros2msg',
                data=request.encode())),
            response=MessageSchema(encoding='cdr', schema=Schema(
                name=f'{topics.SIM_START.type_name}_Response', encoding='ros2msg',
                data=response.encode())))
        services = [Service(topics.qualified(ns, topics.SIM_START.name), schema=schema,
                            handler=self.service_handler(ns)) for ns in namespaces]
        # the SDK's server on loopback, at any free port: clients come through the front (None
        # matches no topic in the moment before the front exists)
        self.front_key_topic: str | None = None
        self.server = foxglove.start_server(
            name='robosalmon', host='127.0.0.1', port=0, context=self.context,
            capabilities=[Capability.ClientPublish, Capability.Services, Capability.Time],
            supported_encodings=['cdr'], server_listener=cast(ServerListener, self),
            services=services)
        try:
            self.front = Front(host, port, self.server.port, allowed_origins, self.front_refusal)
        except FrontError as exc:
            self.server.stop()
            self.reader.destroy_node()
            raise RuntimeError(str(exc)) from None
        self.front_key_topic = self.front.key_topic
        self.port = self.front.port
        node.create_timer(self.period_s, self.pump, clock=steady_clock())
        node.create_timer(discovery_period_s, self.discover, clock=steady_clock())
        self.discover()

    # ---- the server's callbacks (its threads) ------------------------------------------------
    # They only note what changed, under the lock; pump() acts on the net change. A client
    # that subscribes and unsubscribes a thousand times, or sends a path a thousand times,
    # costs one (un)subscription per channel and one path per pump: nothing queues up.
    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.note_subscription(int(client.id), int(channel.id), True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.note_subscription(int(client.id), int(channel.id), False)

    def through_front(self, client_id: int) -> bool:
        """Whether a client came through the front (under the lock); it counts as active."""
        if client_id not in self.trusted:
            return False
        self.trusted[client_id] = self.trusted.pop(client_id)
        return True

    def note_subscription(self, client_id: int, channel_id: int, on: bool) -> None:
        with self.lock:
            if on and not self.through_front(client_id):
                return
            watchers = self.watchers.setdefault(channel_id, set())
            (watchers.add if on else watchers.discard)(client_id)
            self.changed_channels.add(channel_id)

    def front_refusal(self, message: str) -> None:
        """A connection the front refused (its thread)."""
        with self.lock:
            self.refused += 1
            self.refusals.note(message)

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        key = (int(client.id), int(channel.id))
        if str(channel.topic) == self.front_key_topic:  # the front's first frame
            with self.lock:
                self.trusted[key[0]] = None
                while len(self.trusted) > TRUSTED_MAX:
                    del self.trusted[next(iter(self.trusted))]
            return
        with self.lock:
            if not self.through_front(key[0]):
                self.refused += 1
                self.refusals.note(f'client {key[0]} advertised {channel.topic} but did not '
                                   'come through the front: ignored')
                return
            held = self.channels_of.get(key[0], 0)
            over = held >= CLIENT_CHANNELS_MAX and key not in self.client_topics
            if over:
                message = (f'client {key[0]} advertised {channel.topic}: more than '
                           f'{CLIENT_CHANNELS_MAX} channels of one client: ignored')
                self.refusals.note(message)
                first = key[0] not in self.over_limit
                if first:
                    if len(self.over_limit) > TOLD_MAX:
                        self.over_limit.clear()
                    self.over_limit.add(key[0])
        if over:
            if first:  # said to the clients once per client
                self.server.publish_status(message, StatusLevel.Warning)
            return
        topic = self.judge(key, str(channel.topic), str(channel.encoding),
                           str(channel.schema_name))
        with self.lock:
            if key not in self.client_topics:
                self.channels_of[key[0]] = self.channels_of.get(key[0], 0) + 1
            self.client_topics[key] = topic

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        key = (int(client.id), int(client_channel_id))
        with self.lock:
            if self.client_topics.pop(key, None) is not None:
                left = self.channels_of.pop(key[0], 1) - 1
                if left:
                    self.channels_of[key[0]] = left
            self.told.discard(key)
            self.paths.pop(key, None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        with self.lock:  # the latest of each client channel (a path replaces the last)
            if not self.through_front(int(client.id)):
                return  # (its advertisement was refused already)
            self.paths[(int(client.id), int(client_channel_id))] = bytes(data)

    def service_handler(self, namespace: str) -> Callable[[ServiceRequest], bytes]:
        def call(request: ServiceRequest) -> bytes:
            with self.lock:
                through_front = self.through_front(int(request.client_id))
            if not through_front:
                raise RuntimeError('refused: the client did not come through the front')
            done = threading.Event()
            answer: list[bytes | str] = []
            self.calls.put((namespace, answer, done, time.monotonic() + SERVICE_WAIT_S))
            if not done.wait(SERVICE_TIMEOUT_S) or not answer:
                raise RuntimeError(f'{topics.qualified(namespace, topics.SIM_START.name)} did '
                                   f'not answer within {SERVICE_TIMEOUT_S:g} s')
            if isinstance(answer[0], str):
                raise RuntimeError(answer[0])
            return answer[0]
        return call

    # ---- the node's thread -----------------------------------------------------------------
    def discover(self) -> None:
        for name, types in self.node.get_topic_names_and_types():
            if (name in self.forwarded or name in self.unshown
                    or not shown(name, self.namespaces) or len(types) != 1):
                continue
            if self.node.count_publishers(name) == 0:
                continue
            type_name = types[0]
            try:
                schema = message_definition(type_name)
            except (MessageDefinitionError, OSError, ValueError) as exc:
                self.warn(f'{name}: not shown, no message definition of {type_name} ({exc})')
                self.unshown.add(name)
                continue
            channel = Channel(name, schema=Schema(name=type_name, encoding='ros2msg',
                                                  data=schema.encode()),
                              message_encoding='cdr', context=self.context)
            topic = ForwardedTopic(name, type_name, channel, throttled(name))
            self.forwarded[name] = topic
            self.by_channel[channel.id()] = topic

    def follow(self, channel_id: int, watchers: set[int]) -> None:
        """Read what a channel needs while any client watches it."""
        vehicle = self.vehicles.get(channel_id)
        if vehicle is not None:
            vehicle.clients = {(c, channel_id) for c in watchers} | {
                key for key in vehicle.clients if key[1] != channel_id}
            self.follow_vehicle(vehicle)
            return
        topic = self.by_channel.get(channel_id)
        if topic is None:
            return
        topic.clients = set(watchers)
        if topic.clients and topic.subscription is None:
            qos = reader_qos(topic.name)
            if topic.throttled:  # taken at the bridge's rate: no callback per message
                topic.subscription = self.reader.create_subscription(
                    topics.interface_class(topic.type_name), topic.name, _unused, qos, raw=True)
            else:
                topic.subscription = self.node.create_subscription(
                    topics.interface_class(topic.type_name), topic.name, self.forwarder(topic),
                    qos, raw=True)
        elif not topic.clients and topic.subscription is not None:
            owner = self.reader if topic.throttled else self.node
            owner.destroy_subscription(topic.subscription)
            topic.subscription = None

    def forwarder(self, topic: ForwardedTopic) -> Callable[[bytes], None]:
        def forward(data: bytes) -> None:
            topic.channel.log(data, log_time=self.node.get_clock().now().nanoseconds)
        return forward

    def follow_vehicle(self, vehicle: VehicleChannels) -> None:
        """Read odom, tail/state and waypoints of a vehicle while its scene is watched."""
        if vehicle.clients and not vehicle.subscriptions:
            ns = vehicle.namespace

            def on_path(data: bytes) -> None:
                try:
                    vehicle.view.set_path(deserialize_message(
                        data, topics.WAYPOINTS.msg_type))
                except Exception:
                    return
            for topic in (topics.ODOM, topics.TAIL_STATE):
                name = topics.qualified(ns, topic.name)
                vehicle.subscriptions.append(self.reader.create_subscription(
                    topic.msg_type, name, _unused, reader_qos(name), raw=True))
            name = topics.qualified(ns, topics.WAYPOINTS.name)
            vehicle.path_subscription = self.node.create_subscription(
                topics.WAYPOINTS.msg_type, name, on_path, reader_qos(name), raw=True)
        elif not vehicle.clients and vehicle.subscriptions:
            for sub in vehicle.subscriptions:
                self.reader.destroy_subscription(sub)
            vehicle.subscriptions.clear()
            self.node.destroy_subscription(vehicle.path_subscription)
            vehicle.path_subscription = None

    def judge(self, key: tuple[int, int], topic: str, encoding: str, schema_name: str
              ) -> ClientTopic:
        """A client's channel, accepted or not. Viewers advertise the topics of their publish
        tools at connection (the 3D panel's /clicked_point): that alone is no offence, so the
        refusal is said when a message comes."""
        name = topic if topic.startswith('/') else topics.qualified(self.namespaces[0], topic)
        accepted = next((ns for ns in self.namespaces
                         if name == topics.qualified(ns, topics.WAYPOINTS.name)), '')
        reason = ''
        if accepted and (encoding != 'cdr' or schema_name not in PATH_TYPES):
            reason = (f'{topic} must be nav_msgs/msg/Path in cdr, not {schema_name or "?"} in '
                      f'{encoding or "?"}')
            accepted = ''
        elif not accepted:
            reason = (f'publishing on {topic!r} is refused: clients may publish only on '
                      + ', '.join(topics.qualified(ns, topics.WAYPOINTS.name)
                                  for ns in self.namespaces))
        if reason:
            with self.lock:
                self.refusals.note(f'client {key[0]} advertised {topic} ({schema_name}): '
                                   f'{reason}')
        return ClientTopic(topic, encoding, schema_name, accepted, reason)

    def client_message(self, key: tuple[int, int], advertised: ClientTopic | None,
                       data: bytes) -> None:
        if advertised is None:
            return  # the SDK already refused a channel the client never advertised
        if not advertised.accepted:
            self.refuse_once(key, f'client {key[0]}: {advertised.reason}')
            return
        try:
            path = deserialize_message(data, topics.WAYPOINTS.msg_type)
        except Exception as exc:  # rclpy raises bare errors on bad CDR
            self.refuse_once(key, f'client {key[0]}: a message on {advertised.topic} is no '
                             f'nav_msgs/msg/Path ({str(exc)[:80] or type(exc).__name__})')
            return
        try:  # guidance's own check, said to the client that sent it
            waypoints_from_path(path)
        except GuidanceError as exc:
            self.refuse_once(key, f'client {key[0]}: the path on {advertised.topic} is '
                             f'refused: {exc}')
            return
        ns = advertised.accepted
        pub = self.path_pubs.get(ns)
        if pub is None:
            pub = self.node.create_publisher(topics.WAYPOINTS.msg_type,
                                             topics.qualified(ns, topics.WAYPOINTS.name),
                                             topics.WAYPOINTS.qos)
            self.path_pubs[ns] = pub
        pub.publish(path)
        self.log(f'client {key[0]}: a path of {len(path.poses)} poses sent on '
                 f'{topics.qualified(ns, topics.WAYPOINTS.name)}')

    def refuse_once(self, key: tuple[int, int], message: str) -> None:
        """Count a refused message; say it once per client channel (a client may send 50 a
        second)."""
        self.refused += 1
        if key in self.told:
            return
        if len(self.told) > TOLD_MAX:  # clients that vanish leave their keys behind
            self.told.clear()
        self.told.add(key)
        self.refuse(message)

    def refuse(self, message: str) -> None:
        self.warn(message)
        self.server.publish_status(message, StatusLevel.Warning)

    def start_calls(self) -> None:
        """Forward the sim/start calls whose service is there; fail those that waited
        SERVICE_WAIT_S for it."""
        while True:
            try:
                self.waiting_calls.append(self.calls.get_nowait())
            except queue.Empty:
                break
        still = []
        for call in self.waiting_calls:
            namespace, answer, done, give_up_at = call
            client = self.start_clients[namespace]
            name = topics.qualified(namespace, topics.SIM_START.name)
            if not client.service_is_ready():
                if time.monotonic() < give_up_at:
                    still.append(call)
                else:
                    answer.append(f'no service {name}: is the plant running?')
                    done.set()
                continue
            future = client.call_async(topics.SIM_START.srv_type.Request())

            def finished(f: Any, answer: list[bytes | str] = answer,
                         done: threading.Event = done, name: str = name) -> None:
                result = f.result()
                answer.append(serialize_message(result) if result is not None
                              else f'{name} failed')
                done.set()
            future.add_done_callback(finished)
        self.waiting_calls = still

    def pump(self) -> None:
        """What the clients asked for since the last pump, then the latest of each throttled
        channel and the scenes."""
        with self.lock:
            self.refusals.flush()
            changed = {c: set(self.watchers.get(c, ())) for c in self.changed_channels}
            self.changed_channels.clear()
            paths, self.paths = self.paths, {}
            advertised = {key: self.client_topics.get(key) for key in paths}
        for channel_id, watchers in changed.items():
            try:
                self.follow(channel_id, watchers)
            except Exception as exc:  # a type that has no Python module here, an rcl error
                topic = self.by_channel.pop(channel_id, None)
                if topic is not None:
                    self.forwarded.pop(topic.name, None)
                    self.unshown.add(topic.name)
                    topic.channel.close()
                self.warn(f'channel {channel_id}: cannot read it ({exc}); not shown')
        for key, data in paths.items():
            self.client_message(key, advertised[key], data)
        self.start_calls()
        now = time.monotonic()
        stamp = self.node.get_clock().now().nanoseconds
        for topic in self.forwarded.values():
            if (topic.throttled and topic.subscription is not None
                    and now - topic.sent_at >= self.period_s * 0.999):
                taken = latest(topic.subscription)
                if taken is not None:
                    topic.sent_at = now
                    topic.channel.log(taken, log_time=stamp)
        self.server.broadcast_time(stamp)
        for vehicle in self.vehicle_list:
            self.draw(vehicle, stamp, now)

    def draw(self, vehicle: VehicleChannels, stamp: int, now: float) -> None:
        if not vehicle.subscriptions:
            return
        odom_sub, tail_sub = vehicle.subscriptions
        data = latest(odom_sub)
        if data is None:
            return  # nothing new
        tail = latest(tail_sub)
        if tail is not None:
            with contextlib.suppress(wire.WireError):
                values = wire.decode_tail_state(tail).values
                vehicle.tail_joints = tuple(values[5:5 + self.vehicle.joint_count])
        try:
            odom = wire.decode_odometry(data)
        except wire.WireError:
            return
        if not all(map(math.isfinite, (*odom.position, *odom.orientation))):
            return  # (the plant's own status names a diverged state)
        vehicle.view.add_position(odom.position[0], odom.position[1])
        joints = vehicle.tail_joints or (0.0,) * self.vehicle.joint_count
        vehicle.transforms.log(transforms(self.vehicle, vehicle.namespace, odom.stamp_ns,
                                          odom.position, odom.orientation, joints),
                               log_time=stamp)
        if now - vehicle.scene_sent_at >= 0.5 or vehicle.view.changed:
            vehicle.scene_sent_at = now
            vehicle.view.changed = False
            vehicle.scene.log(scene(self.vehicle, vehicle.namespace, odom.stamp_ns,
                                    vehicle.view), log_time=stamp)

    def stop(self) -> None:
        self.front.stop()
        self.server.stop()
        self.reader.destroy_node()

