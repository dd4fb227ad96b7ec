"""``asrl envs`` and ``asrl methods``: the tables of the built-in envs and of the methods."""

from __future__ import annotations

import argparse


def cmd_envs(_: argparse.Namespace) -> int:
    from asrl.envs.catalog import list_envs

    width = max(len(name) for name, _, _ in list_envs())
    for name, rewards, desc in list_envs():
        print(f"{name:<{width}}  rewards: {', '.join(rewards):<40}  {desc}")
    print("Also: any Gymnasium id or MODULE:ATTR (an env class or factory of yours), with "
          "potentials from --potential NAME=MODULE:FUNCTION; any MO-Gymnasium id.")  # fmt: skip
    return 0


def cmd_methods(_: argparse.Namespace) -> int:
    from asrl.methods_info import METHOD_INFO

    width = max(len(n) for n in METHOD_INFO)
    print(f"{'method':<{width}}  {'actions':<20}  {'rewards':<10}  about")
    for m in METHOD_INFO.values():
        rewards = "several" if m.multi_reward else "original"
        print(f"{m.name:<{width}}  {m.actions:<20}  {rewards:<10}  {m.about}")
    print("Methods that weigh several rewards need potentials: a built-in env's, or yours "
          "(--potential NAME=MODULE:FUNCTION).")  # fmt: skip
    return 0
