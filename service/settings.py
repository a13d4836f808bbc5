"""Settings of the service process, from flags and ``FCM_PEOPLE_*`` environment variables.

Every field reads the environment variable ``FCM_PEOPLE_<FIELD>`` (for instance
``FCM_PEOPLE_PORT=8080``, ``FCM_PEOPLE_ZENOH_CONNECT=tcp/10.0.0.2:7447,tcp/10.0.0.3:7447``);
``fcm-people serve`` flags override the environment.  Lists are comma-separated or JSON.
Values that are unsafe or cannot work (a port out of range, a missing model directory or Zenoh
config file, a key prefix with wildcards, limits of zero) fail at start-up with a message naming
the setting.  Nothing is created at import time: build ``Settings()`` where it is needed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AliasChoices, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

__all__ = ["Settings", "ZenohMode", "is_loopback"]

ZenohMode = Literal["peer", "client", "router"]
LogLevel = Literal["DEBUG", "INFO", "WARNING", "ERROR"]
LogFormat = Literal["text", "json"]
EndpointList = Annotated[list[str], NoDecode]

MIB = 1024 * 1024

DEFAULT_DETECT_PROCESSES = 0


def is_loopback(host: str) -> bool:
    """``host`` is a loopback address (127.0.0.0/8, ::1) or ``localhost``."""
    import ipaddress

    host = host.strip().strip("[]")
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _endpoint_loopback(endpoint: str) -> bool:
    """A Zenoh endpoint ``proto/host:port[#...]`` on a loopback host."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    host = address.rsplit(":", 1)[0] if ":" in address else address
    return is_loopback(host)


class Settings(BaseSettings):
    """What ``fcm-people serve`` runs with (see the module docstring for sources)."""

    model_config = SettingsConfigDict(env_prefix="FCM_PEOPLE_", extra="forbid", populate_by_name=True)

    # models
    models_dir: Path | None = Field(
        default=None,
        validation_alias=AliasChoices("FCM_PEOPLE_MODELS_DIR", "FCM_PEOPLE_MODELS"),
        description="model directory; default: the shipped models/ ($FCM_PEOPLE_MODELS is also read)",
    )
    state_dir: Path | None = Field(
        default=None,
        description="where enrolled targets are kept; default: the platform's per-user state folder "
        "(~/.local/state/fcm-people on Linux; /var/lib/fcm-people in the Docker image)",
    )
    mode: Literal["default", "paper"] = Field("default", description="pipeline variant and shape model")
    target: Path | None = Field(None, description="target colour model file (default: target-default.json)")

    # HTTP
    host: str = Field("127.0.0.1", description="HTTP bind address (0.0.0.0 in containers)")
    port: int = Field(8000, ge=1, le=65535, description="HTTP port")

    # Zenoh
    zenoh_enabled: bool = Field(True, description="run the Zenoh front end (off: HTTP only)")
    zenoh_mode: ZenohMode | None = Field(None, description="peer (default), client or router")
    zenoh_connect: EndpointList = Field(default_factory=list, description="endpoints to connect to")
    zenoh_listen: EndpointList = Field(default_factory=list, description="endpoints to listen on")
    zenoh_config: Path | None = Field(None, description="Zenoh JSON5 configuration file")
    key_prefix: str = Field("fcm", description="key expressions are <prefix>/<robot>/frame etc.")

    # ROS 2 robots over rmw_zenoh (service/ros2/, docs/ros2.md); on the Zenoh session above
    ros2: EndpointList = Field(
        default_factory=list, description="ROS 2 robots, NAME or NAME=NAMESPACE (comma-separated)"
    )
    ros2_config: Path | None = Field(None, description="JSON file of ROS 2 robots and their topics")
    ros2_discover: bool = Field(False, description="also serve robots found from rmw_zenoh liveliness tokens")
    ros2_domain_id: int = Field(
        0,
        ge=0,
        le=232,
        validation_alias=AliasChoices("FCM_PEOPLE_ROS2_DOMAIN_ID", "ROS_DOMAIN_ID"),
        description="ROS domain id ($ROS_DOMAIN_ID is also read)",
    )
    ros2_distro: Literal["humble", "jazzy", "kilted", "rolling"] = Field(
        "jazzy", description="the robots' ROS 2 distribution: humble publishes without type hashes"
    )
    ros2_depth_topic: str = Field(
        "camera/camera/aligned_depth_to_color/image_raw", description="depth image, 16UC1 mm or 32FC1 m"
    )
    ros2_color_topic: str = Field(
        "camera/camera/color/image_raw", description="colour registered to depth, rgb8/bgr8 ('': none)"
    )
    ros2_camera_info_topic: str = Field(
        "camera/camera/aligned_depth_to_color/camera_info", description="the depth image's camera_info"
    )
    ros2_detections_topic: str = Field(
        "fcm_people/detections", description="vision_msgs/Detection2DArray out"
    )
    ros2_domains_topic: str = Field("fcm_people/domains", description="fcm_people_msgs/PersonDomainArray out")
    ros2_slop_s: float = Field(
        0.05, ge=0, le=5, description="largest depth-colour stamp difference of a pair, s"
    )

    # limits
    max_body_bytes: int = Field(16 * MIB, ge=1024, le=1024 * MIB, description="largest HTTP body")
    max_frame_pixels: int = Field(4096 * 4096, ge=4, le=1 << 28, description="largest H * W of a frame")
    body_timeout_s: float = Field(
        30.0, gt=0, le=600, description="longest wait for a request body (a stalled client holds a place)"
    )
    max_robots: int = Field(
        32,
        ge=1,
        le=4096,
        description="robots served at once: Zenoh robots with a frame pending or in flight (a frame "
        "from one more is refused: too_many_robots), ROS 2 robots discovered",
    )
    # workers, measured (bench/bench_zenoh.py --seconds 15 --throughput-seconds 15 --workers W,
    # two runs each way, alternating, office1 with colour, detection in the threads): with W = 1
    # against W = 2, 4 robots closed loop 67.8 / 78.4 against 70.0 / 69.5 results/s, service
    # CPU per result 15.0 / 12.9 against 18.1 / 18.3 ms, RSS 190 against 204 MB, p50 at 30 fps
    # 18.0 / 15.7 against 19.1 / 17.8 ms.  A second detection thread adds no frames/s (the GIL)
    # and costs a fifth more CPU, which a robot's other processes need.  Default (0): one
    # thread, or one per detection process (those threads only wait on the processes' pipes).
    workers: int = Field(
        0, ge=0, le=64, description="detection threads (0: one, or one per detection process)"
    )
    # detect_processes, measured with bench/bench_zenoh.py (2 vCPUs otherwise idle, office1
    # 640x480 with colour, 30 fps, then 4 robots closed loop).  With the compiled kernels
    # (commit f6d5eac, docs/speed.md): N = 0, one thread: p50 / p99 9.0 / 11.6 ms, 193 results/s,
    # RSS 200 MB (PSS 158).  Before them (numpy detector, commit 0b54536):
    #   N  threads  Zenoh p50 / p99 at 30 fps   4 robots closed loop   tree RSS (PSS) at the end
    #   0  1        16.9 / 23.7 ms               75 results/s           188 MB (136)
    #   2  2        20.4-20.9 / 34.2-35.1 ms     101-104 results/s      466-468 MB (326-328)
    # and over HTTP (bench/bench_http.py raw wire p50) 16.7 ms with N = 0, 19.0 ms with N = 2:
    # one request at a time gains nothing and pays the pipe.  Each worker process holds its own
    # interpreter, OpenCV, models and heap pad (~145 MB RSS), so two break the 250 MB memory
    # target, and the threads alone now reach 120 results/s.  Default: 0; use --processes 2
    # where memory allows and throughput from many robots matters.
    detect_processes: int = Field(
        DEFAULT_DETECT_PROCESSES,
        ge=0,
        le=64,
        description="detection worker processes (spawned at start, each with its own detector); "
        "0: detect in the threads (the GIL limits them to about one core)",
    )
    max_inflight: int = Field(
        8, ge=1, le=1024, description="HTTP detections admitted at once (running + waiting); more get 503"
    )
    # request bodies are read before a detection place is taken (service/api/bodies.py)
    max_body_reads: int = Field(
        64, ge=1, le=4096, description="HTTP request bodies received at once; more get 503"
    )
    body_buffer_bytes: int = Field(
        128 * MIB,
        ge=1024,
        le=16 * 1024 * MIB,
        description="bytes the request bodies still arriving may hold in all; more get 503",
    )
    min_body_rate: float = Field(
        32 * 1024,
        ge=0,
        description="bytes/s a request body must arrive at on average after body_grace_s, or 408 (0: off)",
    )
    body_grace_s: float = Field(2.0, ge=0, le=600, description="seconds before min_body_rate applies")

    # who may change targets (service/auth.py)
    api_token: SecretStr | None = Field(
        None,
        description="token for enrolling and deleting targets (HTTP 'Authorization: Bearer', Zenoh "
        "attachment); without one, target changes are open only where the service is loopback-only",
    )
    api_token_file: Path | None = Field(None, description="read api_token from this file (a secret)")
    token_for_detect: bool = Field(False, description="detection needs the token too")

    # floors
    floor_tracking: bool = Field(
        True,
        description="each Zenoh robot's floor fitted frame by frame, smoothed, and the prior of its next "
        "frame's fit (service/floor_tracker.py); off: every frame is fitted on its own, as the CLI does",
    )

    # enrolment by reference
    enrol_cache_frames: int = Field(
        32,
        ge=0,
        le=4096,
        description="recently detected frames kept per robot for enrolment by reference (0: off)",
    )
    enrol_cache_bytes: int = Field(
        64 * MIB, ge=64 * 1024, le=16 * 1024 * MIB, description="bytes all robots' kept frames may take"
    )

    # live view (/view/)
    view_max_robots: int = Field(32, ge=1, le=1024, description="robots the live view shows at most")
    view_fps: float = Field(
        10.0, gt=0, le=60, description="live view frames per second and robot at most, while watched"
    )
    view_preview_px: int = Field(
        480, ge=64, le=4096, description="longest side of the live view's frame previews, pixels"
    )
    view_max_viewers: int = Field(16, ge=1, le=256, description="live view pages connected at once")

    # logs
    log_level: LogLevel = "INFO"
    log_format: LogFormat = Field("text", description="text, or json (one object per line)")

    @field_validator("zenoh_connect", "zenoh_listen", "ros2", mode="before")
    @classmethod
    def _split_endpoints(cls, value: object) -> object:
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return value

    @field_validator("zenoh_connect", "zenoh_listen")
    @classmethod
    def _check_endpoints(cls, value: list[str]) -> list[str]:
        for endpoint in value:
            if "/" not in endpoint or endpoint.startswith("/"):
                raise ValueError(f"Zenoh endpoints look like tcp/HOST:PORT, got {endpoint!r}")
        return value

    @field_validator("log_level", mode="before")
    @classmethod
    def _upper(cls, value: object) -> object:
        return value.upper() if isinstance(value, str) else value

    @field_validator("host")
    @classmethod
    def _check_host(cls, value: str) -> str:
        value = value.strip()
        if not value or any(c.isspace() for c in value):
            raise ValueError(f"host must be an address such as 127.0.0.1 or 0.0.0.0, got {value!r}")
        return value

    @field_validator("key_prefix")
    @classmethod
    def _check_prefix(cls, value: str) -> str:
        chunks = value.split("/")
        if not value or any(not c for c in chunks):
            raise ValueError(f"key prefix must be non-empty chunks separated by '/', got {value!r}")
        bad = [c for c in "*$?#" if c in value]
        if bad:
            raise ValueError(
                f"key prefix must not contain Zenoh wildcards or {''.join(bad)!r}, got {value!r}"
            )
        return value

    @model_validator(mode="after")
    def _default_workers(self) -> Settings:
        if self.workers == 0:
            self.workers = max(1, self.detect_processes)
        return self

    @model_validator(mode="after")
    def _check_files(self) -> Settings:
        if self.models_dir is not None and not self.models_dir.is_dir():
            raise ValueError(f"models_dir: {self.models_dir} is not a directory")
        if self.target is not None and not self.target.is_file():
            raise ValueError(f"target: model file {self.target} not found")
        if self.zenoh_config is not None and not self.zenoh_config.is_file():
            raise ValueError(f"zenoh_config: {self.zenoh_config} is not a file")
        if self.ros2_config is not None and not self.ros2_config.is_file():
            raise ValueError(f"ros2_config: {self.ros2_config} is not a file")
        if self.ros2_enabled and not self.zenoh_enabled:
            raise ValueError("ros2: ROS 2 robots are served over Zenoh; drop --no-zenoh")
        if self.api_token_file is not None:
            if self.api_token is not None:
                raise ValueError("give api_token or api_token_file, not both")
            try:
                token = self.api_token_file.read_text(encoding="utf-8").strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"api_token_file: cannot read {self.api_token_file} ({exc})") from None
            self.api_token = SecretStr(token)
        if self.api_token is not None:
            token = self.api_token.get_secret_value()
            if len(token) < 16 or any(c.isspace() or not c.isprintable() or not c.isascii() for c in token):
                raise ValueError(
                    "api_token must be at least 16 printable ASCII characters without spaces "
                    "(for instance: python -c 'import secrets; print(secrets.token_urlsafe(32))')"
                )
        if self.token_for_detect and self.api_token is None:
            raise ValueError("token_for_detect needs api_token (or api_token_file)")
        if self.body_buffer_bytes < self.max_body_bytes:
            raise ValueError(
                f"body_buffer_bytes ({self.body_buffer_bytes}) must be at least max_body_bytes "
                f"({self.max_body_bytes}), or no largest body could be received"
            )
        if self.max_inflight < self.workers:
            raise ValueError(
                f"max_inflight ({self.max_inflight}) must be at least workers ({self.workers}; by "
                "default one per detection process), or some threads never get work"
            )
        return self

    @property
    def ros2_enabled(self) -> bool:
        """Robots are configured or discovered: the ROS 2 front end runs."""
        return bool(self.ros2) or self.ros2_config is not None or self.ros2_discover

    @property
    def http_loopback(self) -> bool:
        """The HTTP server listens on a loopback address only."""
        return is_loopback(self.host)

    def zenoh_json5_overrides(self) -> list[tuple[str, str]]:
        """``(key, json5 value)`` pairs to ``insert_json5`` into the Zenoh config, as zenoh's tools do.

        The mode is inserted when given, or (as ``"peer"``) when there is no config file to
        take it from; endpoints only when given.
        """
        overrides: list[tuple[str, str]] = []
        if self.zenoh_mode is not None or self.zenoh_config is None:
            overrides.append(("mode", json.dumps(self.zenoh_mode or "peer")))
        if self.zenoh_connect:
            overrides.append(("connect/endpoints", json.dumps(self.zenoh_connect)))
        if self.zenoh_listen:
            overrides.append(("listen/endpoints", json.dumps(self.zenoh_listen)))
        return overrides
