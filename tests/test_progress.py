"""Progress lines: rate, ETA and a note, at most one per interval, always the last."""

from otpipe.progress import ProgressLog


def test_progress_lines_are_rate_limited_and_carry_rate_eta_and_note():
    clock = iter([0.0, 10.0, 20.0, 40.0, 45.0])
    lines = []
    log = ProgressLog("train iql seed 0", 1000, "updates", log=lines.append, every_s=30, clock=clock.__next__)
    log.update(100)  # t=0: the first line (no rate yet)
    log.update(300)  # t=10: too soon
    log.update(500)  # t=20: too soon
    log.update(700, "last evaluation 42.0")  # t=40: 600 updates in 40 s
    log.update(1000)  # t=45: the end is always shown
    assert lines == [
        "train iql seed 0: 100/1,000 updates",
        "train iql seed 0: 700/1,000 updates (15 updates/s), ETA 0m20s, last evaluation 42.0",
        "train iql seed 0: 1,000/1,000 updates (20 updates/s)",
    ]


def test_the_rate_forgets_a_pause_once_it_is_a_window_of_lines_back():
    times = [0.0, 30.0, 1030.0, 1060.0, 1090.0, 1120.0]  # 1000 s of pause after the second line
    clock = iter(times)
    lines = []
    log = ProgressLog("train", 10_000, "updates", log=lines.append, every_s=30, window=3, clock=clock.__next__)
    for done in (0, 300, 600, 900, 1200, 1500):  # 10 updates/s whenever it runs
        log.update(done)
    rates = [line.split("(")[1].split(" ")[0] if "(" in line else None for line in lines]
    # over the last 3 lines: the pause weighs while in the window, then is gone
    assert rates == [None, "10", "0.58", "0.85", "0.85", "10"]  # 600/1030, 900/1060, 900/1060, 900/90


def test_a_total_not_known_yet_gives_lines_of_done_alone():
    lines = []
    log = ProgressLog("download", None, "bytes", log=lines.append, every_s=0)
    log.update(10)
    log.total = 20  # learnt later, as a download's length or a labelling's shard count
    log.update(20)
    assert lines[0] == "download: 10 bytes" and lines[-1].startswith("download: 20/20 bytes")
