"""The shared-memory headers (ctypes, layouts of `proto/README.md`) and an iceoryx2 camera
publisher that speaks omnirange's frame service: padded rows, any pixel format, lock-step
acknowledgements. Only `CameraPublisher` needs the `iceoryx2` package."""

import ctypes
import math
import time

from . import keys

RGB8, BGR8, RGBA8, BGRA8, YUYV = 1, 2, 3, 4, 5
BYTES_PER_PIXEL = {RGB8: 3, BGR8: 3, RGBA8: 4, BGRA8: 4, YUYV: 2}
NAN_POSE = (math.nan, math.nan, math.nan)

# The service settings omnirange opens the frame service with (the first side to open a service
# creates it; a subscriber buffer up to this size is accepted).
FRAME_MAX_PUBLISHERS = 1
FRAME_SUBSCRIBER_MAX_BUFFER = 4
ACK_MAX_PUBLISHERS = 4
ACK_SUBSCRIBER_MAX_BUFFER = 16


def _id_bytes(robot_id: str):
    raw = robot_id.encode("utf-8")
    if not 1 <= len(raw) <= 32:
        raise ValueError(f"robot id {robot_id!r}: 1-32 bytes in a header")
    return (ctypes.c_uint8 * 32)(*raw.ljust(32, b"\0"))


class FrameHeader(ctypes.Structure):
    """The user header of a camera frame: 112 bytes (`proto/README.md`, "The camera frame")."""

    _fields_ = [
        ("robot_id", ctypes.c_uint8 * 32),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("width_px", ctypes.c_uint32),
        ("height_px", ctypes.c_uint32),
        ("stride_bytes", ctypes.c_uint32),
        ("pixel_format", ctypes.c_uint32),
        ("odometry_pose", ctypes.c_double * 3),
        ("ground_truth_pose", ctypes.c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "omnirange::FrameHeader"

    @classmethod
    def new(cls, robot_id, seq, stamp_ns, width_px, height_px, stride_bytes, pixel_format,
            odometry_pose, ground_truth_pose=NAN_POSE):
        return cls(_id_bytes(robot_id), seq, stamp_ns, width_px, height_px, stride_bytes, pixel_format,
                   (ctypes.c_double * 3)(*odometry_pose), (ctypes.c_double * 3)(*ground_truth_pose))


class LaserHeader(ctypes.Structure):
    """The user header of a laser sweep: 128 bytes (`proto/README.md`, "The laser sweep")."""

    _fields_ = [
        ("robot_id", ctypes.c_uint8 * 32),
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("angle_min_rad", ctypes.c_double),
        ("angle_increment_rad", ctypes.c_double),
        ("max_range_m", ctypes.c_double),
        ("beams", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("odometry_pose", ctypes.c_double * 3),
        ("ground_truth_pose", ctypes.c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "omnirange::LaserHeader"


class FrameAck(ctypes.Structure):
    """A consumer's acknowledgement: the next frame it wants (16 bytes)."""

    _fields_ = [("consumer_id", ctypes.c_uint64), ("next_seq", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "omnirange::FrameAck"


assert ctypes.sizeof(FrameHeader) == 112 and ctypes.sizeof(LaserHeader) == 128 and ctypes.sizeof(FrameAck) == 16


def padded_stride(width_px: int, pixel_format: int, align: int = 1) -> int:
    """Row stride for `width_px` pixels rounded up to a multiple of `align` bytes."""
    row = width_px * BYTES_PER_PIXEL[pixel_format]
    return -(-row // align) * align


class CameraPublisher:
    """Publishes one robot's frames on `omnirange/<fleet>/<robot>/frame` under an iceoryx2
    prefix, with the acknowledgement protocol of lock-step pacing (`wait_for_ack`)."""

    def __init__(self, iox_prefix: str, fleet: str, robot_id: str, max_frame_bytes: int):
        import iceoryx2 as iox2

        self._iox2 = iox2
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(iox_prefix)
        self.node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)
        self.robot_id = robot_id
        frames = (
            self.node.service_builder(iox2.ServiceName.new(keys.frame_service(fleet, robot_id)))
            .publish_subscribe(iox2.Slice[ctypes.c_uint8])
            .user_header(FrameHeader)
            .max_publishers(FRAME_MAX_PUBLISHERS)
            .subscriber_max_buffer_size(FRAME_SUBSCRIBER_MAX_BUFFER)
            .history_size(0)
            .open_or_create()
        )
        self.frames_service = frames
        self.publisher = frames.publisher_builder().initial_max_slice_len(max_frame_bytes).create()
        acks = (
            self.node.service_builder(iox2.ServiceName.new(keys.ack_service(fleet, robot_id)))
            .publish_subscribe(FrameAck)
            .max_publishers(ACK_MAX_PUBLISHERS)
            .subscriber_max_buffer_size(ACK_SUBSCRIBER_MAX_BUFFER)
            .history_size(0)
            .open_or_create()
        )
        self.acks = acks.subscriber_builder().buffer_size(ACK_SUBSCRIBER_MAX_BUFFER).create()
        self.next_seq_wanted = 0

    def subscribers(self) -> int:
        """Consumers connected to the frame service (the robot's ranger or trainer)."""
        return self.frames_service.dynamic_config.number_of_subscribers

    def update_connections(self) -> None:
        """Connects subscribers that appeared since the publisher was created."""
        self.publisher.update_connections()

    def loan(self, payload_bytes: int):
        """Loans `payload_bytes` of shared memory: returns (sample, writable memoryview). Write
        the pixels straight into the view (e.g. through a numpy array over it), then `send`."""
        sample = self.publisher.loan_slice_uninit(payload_bytes)
        return sample, sample.payload().as_memory_view()

    def send(self, sample, header: FrameHeader) -> None:
        """Sends a loaned frame with its header."""
        ctypes.memmove(sample.user_header_ptr, ctypes.byref(header), ctypes.sizeof(FrameHeader))
        sample.assume_init().send()

    def publish(self, header: FrameHeader, pixels) -> None:
        """Copies `pixels` (bytes-like, exactly the payload: rows `header.stride_bytes` apart)
        into a loan and sends it."""
        data = memoryview(pixels).cast("B")
        sample, view = self.loan(len(data))
        view[:] = data
        self.send(sample, header)

    def poll_acks(self) -> list:
        """Reads every acknowledgement that arrived: returns their `next_seq` values (and keeps
        the highest in `next_seq_wanted`)."""
        wanted = []
        while True:
            sample = self.acks.receive()
            if sample is None:
                return wanted
            wanted.append(int(sample.payload().contents.next_seq))
            self.next_seq_wanted = max(self.next_seq_wanted, wanted[-1])

    def wait_for_ack(self, seq: int, timeout_s: float, resend=None) -> bool:
        """Lock step: waits until the consumer wants a frame after `seq`. `resend()` is called
        when the consumer repeats a request for `seq` or earlier at least 300 ms after the frame
        went out (it connected after the frame was sent, or it restarted). A consumer that says
        nothing (a ranger holding frames until it has the trainer's histogram) is waited for.
        False on timeout."""
        start = sent = time.monotonic()
        while time.monotonic() - start < timeout_s:
            wanted = self.poll_acks()
            if self.next_seq_wanted > seq:
                return True
            if resend is not None and wanted and time.monotonic() - sent > 0.3:
                resend()
                sent = time.monotonic()
            time.sleep(0.002)
        return False
