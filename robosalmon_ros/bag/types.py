"""The message types of a bag's topics, resolved in one place.

A type name comes from a file (the bag's schema), so it never decides which module is imported:
a message class only from the installed ROS interface packages (interface/topics.py), and for any
other type the bag's own ``ros2msg`` definition, parsed by rosbags' type system (a grammar: no
module named by the file is imported). A type neither gives is a clear UnknownTypeError.
"""

import functools
from typing import TYPE_CHECKING, Any

from robosalmon_ros.bag.reader import BagTopic
from robosalmon_ros.bag.writer import BagError
from robosalmon_ros.interface.topics import interface_class

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


class UnknownTypeError(BagError):
    """A topic whose type is neither installed nor defined by the bag in a usable way."""


def topic_class(topic: BagTopic) -> Any:
    """The installed message class of a topic's type (to publish or deserialize with rclpy).

    Raises:
        UnknownTypeError: not an installed ROS interface (or not a type name at all).
    """
    try:
        return interface_class(topic.type)
    except (ImportError, AttributeError, ValueError):
        raise UnknownTypeError(
            f'{topic.name}: type {topic.type[:80]!r} is not an installed ROS interface') from None


@functools.lru_cache(maxsize=64)
def bag_typestore(topic: BagTopic) -> 'Typestore':
    """A rosbags type store holding the type as the bag defines it (and what it depends on).

    Raises:
        UnknownTypeError: the bag holds no usable definition of the type.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    if not topic.definition.strip():
        raise UnknownTypeError(f'{topic.name}: the bag holds no definition of {topic.type!r}')
    try:
        store.register(get_types_from_msg(topic.definition, topic.type))
    except Exception as exc:  # rosbags' parser and type checks raise several kinds
        raise UnknownTypeError(
            f"{topic.name}: the bag's definition of {topic.type[:80]!r} does not parse "
            f'({type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ""})'
        ) from None
    return store


def decode(topic: BagTopic, data: bytes) -> Any:
    """One message of the topic: an rclpy message when the type is installed, else a rosbags
    message from the bag's own definition.

    Raises:
        UnknownTypeError: no way to decode the type.
        BagError: the bytes are not a message of it.
    """
    try:
        cls = topic_class(topic)
    except UnknownTypeError:
        store = bag_typestore(topic)
        try:
            return store.deserialize_cdr(data, topic.type)
        except Exception as exc:  # rosbags' SerdeError and what its generated code raises
            raise BagError(f'{topic.name}: not a {topic.type} message ({exc})') from None
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(data, cls)
    except Exception as exc:  # rclpy raises its C layer's errors unwrapped
        raise BagError(f'{topic.name}: not a {topic.type} message ({exc})') from None
