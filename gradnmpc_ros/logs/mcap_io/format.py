"""
The names and numbers of the ros2-profile MCAP layout that every part of the log side shares.

Profile, encodings, the metadata records of gradnmpc_ros, the separator of nested message
definitions, the "infinite" duration of rosbag2's QoS and the writer's chunking defaults.
"""

MAGIC = b'\x89MCAP0\r\n'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
PARAMETERS_METADATA = 'gradnmpc_ros/parameters'
#: Metadata record of the messages the middleware lost for the recorder: {topic: count}.
LOST_METADATA = 'gradnmpc_ros/lost_messages'
#: Metadata record of the backend each controller said on /diagnostics it computes with:
#: {node: 'numba' or 'numpy (why)'}, written again whenever one is new or changes.
BACKEND_METADATA = 'gradnmpc_ros/backend'
DEFINITION_SEPARATOR = '=' * 80
INFINITE_NS = 2 ** 63 - 1
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_CHUNK_AGE = 1.0
COMPRESSIONS = ('zstd', 'lz4', 'none')
