"""MAVLink codec: usv-swarm's frame codec against pymavlink on the hot telemetry messages.

Microseconds per message for encode and parse(+decode), and their ratio, measured in one run
(compare ratios, not absolute times across days).
"""

from __future__ import annotations

import json
import timeit

from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.mavlink_codec import FrameParser, MavlinkEncoder, decode

MESSAGES = {
    "HEARTBEAT": M.MAVLink_heartbeat_message(11, 3, 217, 15, 4, 3),
    "GLOBAL_POSITION_INT": M.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 584000, 0, 120, -35, 0, 9000),
    "SET_POSITION_TARGET_LOCAL_NED": M.MAVLink_set_position_target_local_ned_message(
        1000, 1, 1, 1, 3527, 0, 0, 0, 1.5, -0.5, 0, 0, 0, 0, 0, 0),
}


def main(n: int = 20000) -> None:
    for name, msg in MESSAGES.items():
        mav = M.MAVLink(None, 1, 1)
        enc = MavlinkEncoder(1, 1)
        raw = msg.pack(mav)
        ref = M.MAVLink(None)
        parser = FrameParser()
        t = lambda f: min(timeit.repeat(f, number=n, repeat=3)) / n * 1e6  # noqa: E731
        row = {"message": name, "pymavlink_pack_us": t(lambda: msg.pack(mav)),
               "ours_encode_us": t(lambda: enc.encode(msg)),
               "pymavlink_parse_us": t(lambda: ref.parse_buffer(raw)),
               "ours_parse_decode_us": t(lambda: decode(parser.feed(raw)[0]))}
        row["encode_speedup"] = row["pymavlink_pack_us"] / row["ours_encode_us"]
        row["parse_speedup"] = row["pymavlink_parse_us"] / row["ours_parse_decode_us"]
        print(json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}))


if __name__ == "__main__":
    main()
