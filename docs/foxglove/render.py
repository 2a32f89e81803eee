"""Draw what the shipped layout (aibo-layout.json) shows, from a real recording, with matplotlib.

This is NOT a screenshot of Foxglove: no Foxglove app runs here. It reads the same channels the
layout's panels read (the camera, /perception, /brain/thresholds, /brain/salient, /brain/state,
/tf, /touch) from an MCAP file written by `aibo experiment 2 --record` and lays them out as the
layout does, so the picture shows the data a viewer gets. The 3D panel is drawn from above (the
room's floor, x east, y north), the touch panel as each sensor's presses against time.

    aibo experiment 2 --minutes 4 --seed 3 --out /tmp/exp --record \
        --robot "emulator://?lockstep=1&pipeline=0"
    python docs/foxglove/render.py /tmp/exp/seed_3/recording.mcap docs/foxglove/layout.png

(`pipeline=0` runs the emulator in the brain's process, where its ground truth, `/tf`, is known.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from aibo_driver.recording.messages import decode_foxglove
from aibo_driver.recording.replay import RecordingReader


def main(recording: str, out: str) -> None:
    series: dict[str, list] = {}
    frames = []
    poses = []  # (robot s, {frame: (x, y)})
    with RecordingReader(recording) as reader:
        for m in reader.messages():
            if m.topic == "/camera/compressed":
                frames.append((m.log_time / 1e9, m.data))
            elif m.topic == "/tf":
                tf = decode_foxglove("foxglove.FrameTransforms", m.data)
                poses.append((m.log_time / 1e9, {t.child_frame_id: (t.translation.x,
                              t.translation.y) for t in tf.transforms}))
            elif m.message_encoding == "json":
                series.setdefault(m.topic, []).append(m.json())
    t0 = frames[0][0]
    perception = series.get("/perception", [])
    pink = [(p["robot_time"] - t0, p["ball_pink_pixels_208"]) for p in perception]
    # the per-decision values (the channel also carries each hill-climbing trial)
    thresholds = [x for x in series.get("/brain/thresholds", []) if "ball_pixels" in x]
    # The camera when the ball first looked near (its pink pixels reached the threshold): the
    # moment Approach Ball stops; the brightest frame is mostly the ball against the lens.
    near = thresholds[0]["ball_pixels"] if thresholds else 4000.0
    ball_seen = next((t for t, px in pink if (px or 0) >= near),
                     max(pink, key=lambda x: x[1] or 0)[0]) + t0
    shown = min(frames, key=lambda f: abs(f[0] - ball_seen))
    image = decode_foxglove("foxglove.CompressedImage", shown[1])
    pixels = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]

    fig = plt.figure(figsize=(17, 8), layout="constrained")
    grid = fig.add_gridspec(4, 3, width_ratios=[1.0, 1.2, 0.9])
    ax = fig.add_subplot(grid[0:2, 0])
    ax.imshow(pixels)
    ax.set_title(f"camera  /camera/compressed  (t = {shown[0] - t0:.1f} s)", fontsize=9)
    ax.axis("off")

    ax = fig.add_subplot(grid[2, 0])
    ax.axis("off")
    states = series.get("/brain/state", [])[-6:]
    cols = ["t (s)", "ball", "destination", "skill", "option", "r_int"]
    rows = [[f"{s['robot_time'] - t0:.0f}", s["ball"], s["destination"], s["skill"],
             s["option"] or "-", f"{s['intrinsic_reward']:.2f}"] for s in states]
    if rows:
        table = ax.table(cellText=rows, colLabels=cols, loc="center", fontsize=7)
        table.auto_set_font_size(False)
        table.set_fontsize(7)
        table.auto_set_column_width(list(range(len(cols))))
    ax.set_title("abstract state  /brain/state  (last decisions)", fontsize=9)

    ax = fig.add_subplot(grid[3, 0])
    ax.axis("off")
    logs = [f"{(e['robot_time'] - t0):6.1f} s  {e.get('option', '')}"
            for e in series.get("/brain/option_created", [])]
    ax.text(0, 1, "\n".join(["options created (/brain/option_created):", *logs[-6:]]),
            va="top", family="monospace", fontsize=8)

    ax = fig.add_subplot(grid[0, 1])
    ax.plot(*zip(*pink, strict=True), lw=0.8, label="pink pixels (208x160)")
    if thresholds:
        ax.step([x["robot_time"] - t0 for x in thresholds], [x["ball_pixels"] for x in thresholds],
                where="post", label="ball threshold")
    ax.set_title("pink pixels and the ball threshold", fontsize=9)
    ax.legend(fontsize=7)

    ax = fig.add_subplot(grid[1, 1])
    tt = [p["robot_time"] - t0 for p in perception]
    ax.plot(tt, [p["tone_left_db"] for p in perception], lw=0.8, label="tone left dB")
    ax.plot(tt, [p["tone_right_db"] for p in perception], lw=0.8, label="tone right dB")
    if thresholds:
        ax.step([x["robot_time"] - t0 for x in thresholds], [x["sound_db"] for x in thresholds],
                where="post", label="sound threshold")
    ax.set_title("sound levels (dB) and the sound threshold", fontsize=9)
    ax.legend(fontsize=7)

    ax = fig.add_subplot(grid[2:, 1])
    salient = series.get("/brain/salient", [])
    for event in sorted({s["event"] for s in salient}):
        pts = [(s["robot_time"] - t0, s["intrinsic_reward"]) for s in salient
               if s["event"] == event]
        ax.plot(*zip(*pts, strict=True), "o-", ms=4, label=event)
    ax.set_title("intrinsic reward per salient event  /brain/salient", fontsize=9)
    ax.set_xlabel("robot time since the run's start (s)")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(grid[0:3, 2])
    if poses:
        size = 1.22  # the 4 ft room
        ax.add_patch(plt.Rectangle((0, 0), size, size, fill=False, lw=1.5))
        shown_pose = min(poses, key=lambda p: abs(p[0] - shown[0]))[1]
        track = [p[1]["body"] for p in poses if "body" in p[1]]
        ax.plot(*zip(*track, strict=True), lw=0.5, color="0.7", label="body, the whole run")
        marks = {"body": ("k", "s"), "ball": ("deeppink", "o"), "speaker": ("tab:blue", "^"),
                 "experimenter": ("tab:green", "P")}
        for name, (colour, marker) in marks.items():
            if name in shown_pose:
                ax.plot(*shown_pose[name], marker, color=colour, ms=9, label=name)
        ax.set_xlim(-0.1, size + 0.4)
        ax.set_ylim(-0.1, size + 0.1)
        ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no /tf in this recording\n(a subprocess emulator or a real robot)",
                ha="center", va="center", fontsize=8)
        ax.axis("off")
    ax.set_title(f"3D panel from above  /tf  (world frame, t = {shown[0] - t0:.1f} s)",
                 fontsize=9)

    ax = fig.add_subplot(grid[3, 2])
    touches = series.get("/touch", [])
    sensors = sorted({x["sensor"] for x in touches})
    for row, sensor in enumerate(sensors):
        pressed = [x["robot_time"] - t0 for x in touches
                   if x["sensor"] == sensor and x["event"] == "press"]
        ax.plot(pressed, [row] * len(pressed), "|", ms=12)
    ax.set_yticks(range(len(sensors)), sensors, fontsize=7)
    ax.set_xlim(0, frames[-1][0] - t0)
    ax.set_title("touch presses  /touch" + ("" if touches else " (none in this run)"),
                 fontsize=9)
    ax.set_xlabel("robot time since the run's start (s)")

    fig.suptitle(f"the channels of aibo-layout.json, drawn from {Path(recording).name} "
                 "(matplotlib, not a Foxglove screenshot)", fontsize=10)
    fig.savefig(out, dpi=90)
    sys.stdout.write(json.dumps({"out": out, "frames": len(frames)}) + "\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
