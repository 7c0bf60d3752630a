"""Log downloads of a 3.4 MB log from `quadstack sitl` at speed 1 by MAVProxy (`log download`, typed at its
prompt) and MAVSDK (its native binding), driven as `quadstack bench mavlink-log` drives them
(quadstack/bench/log_download.py): each saved file must equal the log byte for byte (its bytes are random:
the transfer never looks inside). MAVProxy's figures come from its own clock ("Finished downloading ...
kbyte/sec") and from its telemetry log (mav.tlog), whose LOG_REQUEST_DATA after the first are its
re-requests. The floors here are what a busy 2-core machine still reaches; the targets are the benchmark's,
on a quiet one."""

import os

from sitl_helpers import free_udp_port

from flightstack.params import PARAMETERS
from quadstack.bench.log_download import mavproxy_downloads, mavsdk_downloads, write_log

LOG_SIZE = 3_400_000  # bytes, the size of the log in the report
#: The target is 200 kB/s with under 1 % asked again (`quadstack bench mavlink-log`, quiet machine); MAVProxy
#: spends 165-250 us of CPU per LOG_DATA, so what it reaches follows the share of a core it gets. Measured with
#: other engineers' test runs at load average 14-19: 83-106 kB/s with 41-88 % of the log asked again; at 35:
#: 66 kB/s and 100 %.
MIN_KBPS = 30
MAX_REREQUESTED = 3.0
#: MAVSDK asks for 46 080 bytes at a time, which go at the link's rate (about 330 kB/s of log): 305-322 kB/s at
#: load 12-16.
MAVSDK_MIN_KBPS = 100


def test_mavproxy_log_download_rate(start_sitl, tmp_path):
    """MAVProxy lists the logs and downloads the 3.4 MB one: the saved file is the log, at MIN_KBPS or more by
    MAVProxy's own clock, with less than MAX_REREQUESTED of it asked again."""
    content = write_log(tmp_path / "logs", LOG_SIZE)
    proxy_port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[proxy_port], log_dir=tmp_path / "logs")
    (tmp_path / "mavproxy").mkdir()
    (d,) = mavproxy_downloads(proxy_port, tmp_path / "mavproxy", content, 1, len(PARAMETERS))
    print(f"MAVProxy log download: {LOG_SIZE / 1e6:.1f} MB at {d['kbps']:.0f} kB/s, {d['retries']} re-requests, "
          f"{d['rerequested']:.1%} of the log asked for again ({d['requests']} LOG_REQUEST_DATA), "
          f"{d['cpu_us_per_log_data']:.0f} us of MAVProxy's CPU per LOG_DATA; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    assert d["kbps"] >= MIN_KBPS and d["rerequested"] < MAX_REREQUESTED, d
    assert sitl.stop()[0] == 0


def test_mavsdk_log_download_rate(start_sitl, tmp_path):
    """MAVSDK downloads the 3.4 MB log chunk by chunk: the saved file is the log, at MAVSDK_MIN_KBPS or more."""
    content = write_log(tmp_path / "logs", LOG_SIZE)
    port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[port], log_dir=tmp_path / "logs")
    (kbps,) = mavsdk_downloads(port, tmp_path, content, 1)
    print(f"MAVSDK log download: {LOG_SIZE / 1e6:.1f} MB at {kbps:.0f} kB/s; load average {os.getloadavg()[0]:.1f}",
          flush=True)
    assert kbps >= MAVSDK_MIN_KBPS
    assert sitl.stop()[0] == 0
