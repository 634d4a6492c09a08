"""Every zenoh key and iceoryx2 service name of a fleet (mirrors `proto/src/keys.rs`)."""


def histogram(fleet: str) -> str:
    return f"omnirange/{fleet}/histogram"


def calibration(fleet: str, camera_model: str) -> str:
    return f"omnirange/{fleet}/calibration/{camera_model}"


def scan(fleet: str, robot_id: str) -> str:
    return f"omnirange/{fleet}/robot/{robot_id}/scan"


def all_scans(fleet: str) -> str:
    return f"omnirange/{fleet}/robot/*/scan"


def pose_correction(fleet: str, robot_id: str) -> str:
    return f"omnirange/{fleet}/robot/{robot_id}/pose"


def map_update(fleet: str) -> str:
    return f"omnirange/{fleet}/map/update"


def map_snapshot(fleet: str) -> str:
    return f"omnirange/{fleet}/map"


def alive(fleet: str, node_id: str) -> str:
    return f"omnirange/{fleet}/alive/{node_id}"


def frame_service(fleet: str, robot_id: str) -> str:
    return f"omnirange/{fleet}/{robot_id}/frame"


def laser_service(fleet: str, robot_id: str) -> str:
    return f"omnirange/{fleet}/{robot_id}/laser"


def ack_service(fleet: str, robot_id: str) -> str:
    return f"omnirange/{fleet}/{robot_id}/frame_ack"
