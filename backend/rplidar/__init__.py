"""Slamtec RPLIDAR A1 serial protocol (docs/rplidar.md), sans-I/O, both sides.

Host side (`rplidar://`, the firmware model): :func:`request` and the ``*_request`` helpers
build commands, :class:`HostParser` turns the A1's bytes into events — :class:`Descriptor`,
:class:`DeviceInfo`, :class:`DeviceHealth`, :class:`SampleRate`, :class:`LidarConf` and, while
scanning, :class:`ScanSamples` batches (NumPy arrays, one batch per ``feed``) decoded from
standard 5-byte samples, legacy express capsules or ultra capsules alike.

Device side (the emulator, the virtual robot's A1 model): :class:`DeviceParser` turns the
host's bytes into :class:`Request` s; ``encode_*`` build descriptors, response bodies and
5-byte scan samples (vectorised); :class:`CapsuleWriter` builds express capsules.

One module per concern, all re-exported here (import from ``backend.rplidar``):
``_protocol`` (constants, requests, response types, encoders), ``_capsules`` (express and
ultra capsules, both directions), ``_scan`` (SCAN samples on the host: resync rule, fast
path), ``_host`` (:class:`HostParser`), ``_device`` (:class:`DeviceParser`).
"""

from ._capsules import (
    CAPSULE_QUALITY,
    CapsuleWriter,
    angle_offset_deg,
    decode_capsules,
    decode_ultra_capsules,
    ultra_angle_offset_q16,
    varbitscale_decode,
    varbitscale_encode,
)
from ._device import DeviceParser
from ._host import HostParser
from ._protocol import (
    A1_COMMANDS,
    CAPSULE_LEN,
    CAPSULE_SAMPLES,
    CONF_DATA_MAX,
    DESCRIPTOR_LEN,
    DESCRIPTOR_SYNC,
    EXPRESS_DESCRIPTOR,
    HEALTH_DESCRIPTOR,
    INFO_DESCRIPTOR,
    Q6_TURN,
    QUALITY_MIN,
    SAMPLE_LEN,
    SAMPLERATE_DESCRIPTOR,
    SCAN_DESCRIPTOR,
    SCAN_DESCRIPTORS,
    SERIAL_LEN,
    SYNC,
    ULTRA_DESCRIPTOR,
    ULTRA_LEN,
    ULTRA_SAMPLES,
    Command,
    ConfType,
    DataType,
    Descriptor,
    DeviceHealth,
    DeviceInfo,
    HealthStatus,
    HostEvent,
    LidarConf,
    Request,
    SampleRate,
    ScanMode,
    ScanSamples,
    SendMode,
    encode_descriptor,
    encode_health,
    encode_info,
    encode_lidar_conf,
    encode_samplerate,
    encode_samples,
    express_scan_request,
    lidar_conf_request,
    parse_lidar_conf_request,
    request,
)
from ._scan import decode_samples

__all__ = [
    "A1_COMMANDS",
    "CAPSULE_LEN",
    "CAPSULE_QUALITY",
    "CAPSULE_SAMPLES",
    "CONF_DATA_MAX",
    "DESCRIPTOR_LEN",
    "DESCRIPTOR_SYNC",
    "EXPRESS_DESCRIPTOR",
    "HEALTH_DESCRIPTOR",
    "INFO_DESCRIPTOR",
    "Q6_TURN",
    "QUALITY_MIN",
    "SAMPLE_LEN",
    "SAMPLERATE_DESCRIPTOR",
    "SCAN_DESCRIPTOR",
    "SCAN_DESCRIPTORS",
    "SERIAL_LEN",
    "SYNC",
    "ULTRA_DESCRIPTOR",
    "ULTRA_LEN",
    "ULTRA_SAMPLES",
    "CapsuleWriter",
    "Command",
    "ConfType",
    "DataType",
    "Descriptor",
    "DeviceHealth",
    "DeviceInfo",
    "DeviceParser",
    "HealthStatus",
    "HostEvent",
    "HostParser",
    "LidarConf",
    "Request",
    "SampleRate",
    "ScanMode",
    "ScanSamples",
    "SendMode",
    "angle_offset_deg",
    "decode_capsules",
    "decode_samples",
    "decode_ultra_capsules",
    "encode_descriptor",
    "encode_health",
    "encode_info",
    "encode_lidar_conf",
    "encode_samplerate",
    "encode_samples",
    "express_scan_request",
    "lidar_conf_request",
    "parse_lidar_conf_request",
    "request",
    "ultra_angle_offset_q16",
    "varbitscale_decode",
    "varbitscale_encode",
]
