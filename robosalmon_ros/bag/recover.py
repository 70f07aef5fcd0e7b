"""``robosalmon recover``: a finalized, indexed copy of a bag whose recorder was killed.

The killed file's complete records are read in file order (bag/reader.py), sorted by log time
and written to a new bag with the original schemas, QoS and type hashes, so rosbags, the mcap
reader and ``ros2 bag`` open it. The original is left as it is.
"""

from dataclasses import dataclass
from pathlib import Path

from robosalmon_ros.bag.msgdef import MessageDefinitionError, message_definition
from robosalmon_ros.bag.reader import BagTopic, open_bag
from robosalmon_ros.bag.types import UnknownTypeError, bag_typestore, topic_class
from robosalmon_ros.bag.writer import BagError, BagWriter


@dataclass(frozen=True)
class Recovered:
    directory: Path
    messages: int
    topics: int
    problems: tuple[str, ...]  # what was found wrong with the original


def default_destination(source: Path) -> Path:
    """``BAG_recovered`` beside a bag folder, or beside an ``.mcap`` file's stem."""
    base = source.parent / (source.stem if source.is_file() else source.name)
    return base.with_name(base.name + '_recovered')


def recover(source: Path, destination: Path) -> Recovered:
    """Copy every readable message of ``source`` into a new bag at ``destination`` (which must
    not exist or be empty); raises BagError when nothing can be read or written."""
    bag = open_bag(source)
    problems = list(bag.problems)
    writer = BagWriter(destination)
    try:
        infos = {}
        for topic in bag.topics.values():
            if not topic.type:
                continue  # a channel without a schema cannot be replayed or decoded
            definition = usable_definition(topic, problems)
            if definition is None:
                continue
            infos[topic.name] = writer.add_topic(
                topic.name, topic.type, topic.offered_qos_profiles, topic.type_hash,
                definition=definition)
        for msg in bag.messages(infos):
            writer.write(infos[msg.topic], msg.log_time_ns, msg.publish_time_ns, msg.data)
    finally:
        writer.close()
    if writer.message_count == 0 and bag.message_count:
        raise BagError(f'no message of {source} could be copied')
    return Recovered(destination, writer.message_count, len(writer.topics), tuple(problems))


def usable_definition(topic: BagTopic, problems: list[str]) -> str | None:
    """The bag's definition of the topic's type when it parses, else the installed one (a
    copy readers can open); None, with a line in ``problems``, when there is neither."""
    try:
        bag_typestore(topic)
    except UnknownTypeError as exc:
        try:
            topic_class(topic)
            definition = message_definition(topic.type)
        except (UnknownTypeError, MessageDefinitionError):
            problems.append(f'{exc}: {topic.name} is left out of the copy')
            return None
        problems.append(f'{exc}: the installed definition is written instead')
        return definition
    return topic.definition
