"""A node's endpoints on the registry's topics, and what the graph shows of them: publishers
and subscriptions with the registry's type and QoS, the readiness check of links, the nodes of
endpoint infos."""

from collections.abc import Callable, Iterable
from typing import Any

from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node

from robosalmon_ros.interface.topics import Topic


def unmatched(node: Node, links: Iterable[tuple[str, int, int]]) -> list[str]:
    """The links the graph does not show yet, each ``(topic, at least N publishers, at least M
    subscribers)``, named with the counts the graph shows: the one readiness check of the
    commands and the plant's start barrier."""
    missing = []
    for topic, pubs, subs in links:
        have_pubs, have_subs = node.count_publishers(topic), node.count_subscribers(topic)
        if have_pubs < pubs or have_subs < subs:
            missing.append(f'{topic} ({have_pubs}/{pubs} publishers, {have_subs}/{subs} '
                           'subscribers)')
    return missing


def advertise(node: Node, topic: Topic,
              event_callbacks: PublisherEventCallbacks | None = None) -> Any:
    """A publisher on a registry topic, with its type and QoS."""
    return node.create_publisher(topic.msg_type, topic.name, topic.qos,
                                 event_callbacks=event_callbacks)


def subscribe(node: Node, topic: Topic, callback: Callable[[Any], None], raw: bool = False
              ) -> Any:
    """A subscription to a registry topic, with its type and QoS (``raw``: the CDR bytes)."""
    return node.create_subscription(topic.msg_type, topic.name, callback, topic.qos, raw=raw)

def endpoint_node(info: Any) -> str:
    """The node of an endpoint info, as /namespace/name."""
    return f'{info.node_namespace.rstrip("/")}/{info.node_name}'


def node_names(infos: Iterable[Any]) -> str:
    """The nodes of endpoint infos, as /namespace/name."""
    return ', '.join(sorted(endpoint_node(i) for i in infos))


def is_own_endpoint(node: Node, info: Any) -> bool:
    """Whether the endpoint info (of get_publishers_info_by_topic, say) is ``node``'s."""
    return bool((info.node_name, info.node_namespace) == (node.get_name(), node.get_namespace()))
