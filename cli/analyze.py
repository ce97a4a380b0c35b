"""``rths analyze`` and ``rths replay``: what a run left behind, read back (:mod:`rths.sites.recording.analyze`,
:mod:`rths.sites.recording.replay`)."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub) -> None:
    from rths.sites.recording.analyze import add_analyze_arguments, analyze_main
    from rths.sites.recording.replay import add_replay_arguments, replay_main

    a = sub.add_parser(
        "analyze", help="recompute the criteria of a recorded run and plot it",
        description="Merge the sites' MCAP recordings by step index, recompute every criterion (equal to "
                    "the live summary) and plot tracking, error, force-displacement, the tracking frequency "
                    "response and loop timing.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_analyze_arguments(a)

    def analyze(args) -> int:   # the outputs checked before the analysis: a typo must not lose its minutes
        from rths.cli.common import check_folder, check_output

        check_output(args.json, "--json")
        check_folder(args.plots, "--plots")
        return analyze_main(args)

    a.set_defaults(func=analyze)
    r = sub.add_parser(
        "replay", help="republish a recording on zenoh at its recorded pace",
        description="Republish the recorded streams of an MCAP file on zenoh (and optionally to the Foxglove "
                    "app) at their recorded pace.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_replay_arguments(r)
    r.set_defaults(func=replay_main)
