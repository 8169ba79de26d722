"""
The QoS profiles of a channel as rosbag2 stores them: ``offered_qos_profiles`` YAML.

Replay offers the recorded profiles again, so a late subscriber to a transient-local topic
still gets its last message, as it did in the recorded run.
"""

from dataclasses import dataclass
from typing import Any, Dict, Iterable, List

from gradnmpc_ros.logs.mcap_io.format import INFINITE_NS
import yaml


_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
               5: 'best_available'}
_FOXY_INFINITIES = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


@dataclass(frozen=True)
class QosProfile:
    """
    One offered QoS profile, the fields of rosbag2's ``offered_qos_profiles`` entries.

    Policies are the lower-case names of rmw (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``); durations are nanoseconds, :data:`INFINITE_NS` for unlimited.
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = 'automatic'
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> Dict[str, Any]:
        """Return the mapping rosbag2 writes (durations as ``{sec, nsec}``)."""
        def duration(ns: int) -> Dict[str, int]:
            sec, nsec = divmod(int(ns), 1_000_000_000)
            return {'sec': sec, 'nsec': nsec}
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': duration(self.deadline_ns),
            'lifespan': duration(self.lifespan_ns),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': duration(self.liveliness_lease_duration_ns),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, item: Dict[str, Any]) -> 'QosProfile':
        """Build a profile from one rosbag2 entry (string or legacy integer policies)."""
        def policy(key: str, table: Dict[int, str], default: str) -> str:
            value = item.get(key, default)
            if isinstance(value, bool):
                raise ValueError(f'QoS {key} {value!r} is not a policy name')
            if isinstance(value, int):
                return table.get(value, 'unknown')
            return str(value).lower()

        def duration(key: str) -> int:
            value = item.get(key)
            if value is None:
                return INFINITE_NS
            sec, nsec = int(value.get('sec', 0)), int(value.get('nsec', 0))
            if (sec, nsec) in _FOXY_INFINITIES:
                return INFINITE_NS
            return min(sec * 1_000_000_000 + nsec, INFINITE_NS)

        return cls(
            history=policy('history', _HISTORY, 'keep_last'),
            depth=int(item.get('depth', 0)),
            reliability=policy('reliability', _RELIABILITY, 'reliable'),
            durability=policy('durability', _DURABILITY, 'volatile'),
            deadline_ns=duration('deadline'),
            lifespan_ns=duration('lifespan'),
            liveliness=policy('liveliness', _LIVELINESS, 'automatic'),
            liveliness_lease_duration_ns=duration('liveliness_lease_duration'),
            avoid_ros_namespace_conventions=bool(item.get('avoid_ros_namespace_conventions',
                                                          False)),
        )


def qos_to_yaml(profiles: Iterable[QosProfile]) -> str:
    """Serialize offered profiles as the YAML sequence of a rosbag2 ``offered_qos_profiles``."""
    items = [p.to_dict() for p in profiles]
    if not items:
        return ''
    return yaml.safe_dump(items, default_flow_style=False, sort_keys=False).rstrip('\n')


def qos_from_yaml(text: str) -> List[QosProfile]:
    """Parse an ``offered_qos_profiles`` string; ValueError naming the problem."""
    if not text or not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f'offered_qos_profiles is not a list of mappings: {text[:80]!r}')
    return [QosProfile.from_dict(i) for i in items]
