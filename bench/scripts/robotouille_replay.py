#!/usr/bin/env python3
"""Replays PACE's recorded action sequences in Robotouille's own Python environment.

Peer of `sim_bench` (bench/src/bin/sim_bench.rs). Nothing of Robotouille is vendored
here: the script imports it from a source checkout given with --src (or
$ROBOTOUILLE_SRC). Importing `robotouille.env` runs robotouille/__init__.py, which pulls in
the simulator, the LLM agents, the tree's own pddlgym and the video recorder. Stepping uses
none of them, so every third-party module of that chain that is not installed (pygame, cv2,
openai, google.generativeai, anthropic, torch, transformers, matplotlib, imageio, skimage,
PIL, ...: see IMPORT_ONLY) is replaced by an inert STUB before importing. The venv needs
gym, numpy and omegaconf (robotouille_simulator.py imports omegaconf.DictConfig). A STUB
called after the import (i.e. while stepping) is reported and fails the run.

Two modes (both may be given):
  --check-traces DIR   replay the golden traces (optimal plans) and compare, step by
                       step, the observation text, the valid-action list, the true
                       predicates, the special-effect list and `done` with the recorded
                       values. Exit status 1 on any mismatch.
  --walks FILE         replay the walk file written by `sim_bench walk --actions-out`,
                       timing every env step, and compare each walk's final
                       observation with the one the Rust simulator recorded.

Timed per step (time.perf_counter_ns around the call only):
  env_step    RobotouilleEnv.step([(action, args)]): State.step plus the observation
              text the env returns (which enumerates the valid actions).
  state_step  State.step([(action, args)]) alone (second pass, no observation).
The (action, args) pair for an action string is looked up in
State.get_valid_actions_and_str() outside the timed region, as an agent loop does.
"""

import argparse
import copy
import glob
import importlib.abc
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
import types


# Modules that Robotouille's import chain pulls in but stepping never uses.
# `from robotouille.env import RobotouilleEnv` runs robotouille/__init__.py, which imports
# the simulator (pygame, omegaconf), the LLM agents, the tree's own pddlgym and the video
# recorder. None of them is called by RobotouilleEnv.reset/step or State.step. Each module
# below that is NOT importable in this interpreter is replaced by an inert STUB (see
# StubFinder); a module that is installed is always imported for real.
IMPORT_ONLY = {
    "pygame": "rendering: renderer/, utils/robotouille_input.py, robotouille_simulator.py, agents",
    "cv2": "utils/video_recorder.py (video of a run)",
    "openai": "LLM agents: agents/*_agent.py, agents/prompt_builder/prompt_llm.py",
    "google.generativeai": "LLM agents: agents/prompt_builder/prompt_llm.py",
    "anthropic": "LLM agents: agents/prompt_builder/prompt_llm.py",
    "torch": "LLM agents (local models): agents/prompt_builder/prompt_llm.py",
    "transformers": "LLM agents (local models): agents/prompt_builder/prompt_llm.py",
    "gpt_cost_estimator": "LLM agents: agents/prompt_builder/prompt_llm.py",
    "matplotlib": "the tree's pddlgym: pddlgym/__init__.py, pddlgym/rendering/",
    "imageio": "the tree's pddlgym: pddlgym/core.py, pddlgym/rendering/",
    "skimage": "the tree's pddlgym: pddlgym/rendering/utils.py",
    "PIL": "the tree's pddlgym: pddlgym/rendering/utils.py",
}


def importable(name):
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a parent package is missing
        return False


STUB_CALLS = []  # qualified names of STUB attributes called, in order


class _Inert:
    """What any attribute of a STUB module is. Anything may be done with it at import time
    (name it, call it, index it, subclass it, decorate with it) and it yields another _Inert;
    every call is recorded in STUB_CALLS so that a STUB used while stepping is reported."""

    def __init__(self, qualname):
        self._qualname = qualname

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Inert(f"{self._qualname}.{name}")

    def __call__(self, *args, **kwargs):
        STUB_CALLS.append(self._qualname)
        return _Inert(f"{self._qualname}()")

    def __getitem__(self, key):
        return _Inert(f"{self._qualname}[]")

    def __mro_entries__(self, bases):
        return (object,)

    def __array__(self, dtype=None, copy=None):
        # pddlgym/rendering/ loads its sprites with plt.imread at import time and rotates
        # them with np.rot90: as an array, an _Inert is a blank 1x1 RGBA image.
        import numpy
        return numpy.zeros((1, 1, 4), dtype=dtype or numpy.float32)


class _StubModule(types.ModuleType):
    """A STUB package: every attribute is an _Inert, every submodule another STUB."""

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Inert(f"{self.__name__}.{name}")


class StubFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves a STUB for each root in `roots` and for anything imported below it."""

    def __init__(self, roots):
        self.roots = set(roots)

    def find_spec(self, fullname, path=None, target=None):
        if any(fullname == r or fullname.startswith(r + ".") for r in self.roots):
            return importlib.util.spec_from_loader(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        return _StubModule(spec.name)

    def exec_module(self, module):
        module.__path__ = []
        module.__file__ = f"<STUB {module.__name__}>"


def stub_import_only_modules():
    """Installs a STUB for every IMPORT_ONLY module that is not importable; returns their names.
    For a dotted name the shallowest missing package is stubbed (`google` if there is no
    `google` package at all, else only `google.generativeai`)."""
    roots = []
    for name in IMPORT_ONLY:
        parts = name.split(".")
        for i in range(1, len(parts) + 1):
            prefix = ".".join(parts[:i])
            if not importable(prefix):
                roots.append(prefix)
                break
    if roots:
        sys.meta_path.insert(0, StubFinder(roots))
    return roots


class NullRenderer:
    """Stands in for RobotouilleRenderer: the env calls reset() on env.reset()."""

    def reset(self):
        pass

    def render(self, *args, **kwargs):
        return None


def import_robotouille(src):
    src = os.path.abspath(src)
    sys.path.insert(0, src)
    os.chdir(src)  # the env opens domain_json["input_json"] relative to the checkout
    stubbed = stub_import_only_modules()
    from robotouille.env import RobotouilleEnv  # noqa: E402
    from environments.env_generator import builder  # noqa: E402
    return RobotouilleEnv, builder, stubbed


class Peer:
    def __init__(self, src, instances_dir, domain_file):
        self.RobotouilleEnv, self.builder, self.stubbed = import_robotouille(src)
        self.instances_dir = os.path.abspath(instances_dir)
        domain_file = domain_file or os.path.join(os.path.abspath(src), "domain", "robotouille.json")
        with open(domain_file) as f:
            self.domain_json = json.load(f)
        self.cache = {}

    def make_env(self, instance_file):
        """What create_robotouille_env does after loading (seed=None: the instance file
        already is the generated environment): sort by (x, y), ID the objects, build the env."""
        path = instance_file
        if not os.path.isabs(path):
            path = os.path.join(self.instances_dir, os.path.relpath(path, "instances")
                                if path.startswith("instances/") else path)
        if path not in self.cache:
            with open(path) as f:
                env_json = json.load(f)
            for field in ["stations", "items", "players", "containers", "meals"]:
                if field in env_json:
                    env_json[field].sort(key=lambda e: (e["x"], e["y"]))
            _, env_json = self.builder.build_problem(env_json)
            for field in ["stations", "items", "players", "containers", "meals"]:
                for e in env_json.get(field, []):
                    want = e.get("object_name")
                    if want is not None and want != e["name"]:
                        raise SystemExit(f"{path}: builder named {e['name']}, instance says {want}")
            self.cache[path] = self.RobotouilleEnv(self.domain_json, env_json, NullRenderer())
        env = self.cache[path]
        obs, _ = env.reset()
        return env, obs


def pred_str(pred):
    return f"{pred.name}({', '.join(p.name for p in pred.params)})"


def true_predicates(state):
    return sorted(pred_str(p) for p, v in state.predicates.items() if v)


def sfx_json(e):
    name = type(e).__name__
    out = {"type": name, "arg": e.arg.name if e.arg is not None else None, "completed": e.completed}
    if name == "ConditionalEffect":
        out["conditions"] = [[pred_str(p), v] for p, v in e.condition.items()]
    out["effects"] = [[pred_str(p), v] for p, v in e.effects.items()]
    if hasattr(e, "current_time"):
        out["current_time"] = e.current_time
        out["goal_time"] = e.goal_time
    if hasattr(e, "current_repetitions"):
        out["current_repetitions"] = e.current_repetitions
        out["goal_repetitions"] = e.goal_repetitions
    nested = [sfx_json(n) for n in e.special_effects]
    if nested:
        out["nested"] = nested
    return out


def sfx_matches(mine, ref):
    """Compares the fields the trace records (a trace may omit empty ones)."""
    for k, v in ref.items():
        if k == "nested":
            if len(v) != len(mine.get("nested", [])):
                return False
            if not all(sfx_matches(a, b) for a, b in zip(mine["nested"], v)):
                return False
        elif mine.get(k) != v:
            return False
    return "nested" not in mine or "nested" in ref


def lookup(state, text):
    valid, strs = state.get_valid_actions_and_str()
    try:
        return valid[strs.index(text)]
    except ValueError:
        raise SystemExit(f"action {text!r} is not among Robotouille's valid actions {strs}")


def check_traces(peer, trace_dir):
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "*.json"), recursive=True))
    bad = 0
    steps = 0
    for f in files:
        with open(f) as fh:
            trace = json.load(fh)
        env, obs = peer.make_env(trace["instance_file"])
        state = env.current_state
        problems = []
        init = trace["initial"]
        _, strs = state.get_valid_actions_and_str()
        if obs != init["observation"]:
            problems.append("t=0 observation")
        if strs != init["valid_actions"]:
            problems.append("t=0 valid_actions")
        if true_predicates(state) != init["true_predicates"]:
            problems.append("t=0 true_predicates")
        for rec in trace["steps"]:
            action = lookup(env.current_state, rec["action"])
            obs, _, done, _ = env.step([action])
            steps += 1
            state = env.current_state
            t = rec["t"]
            _, strs = state.get_valid_actions_and_str()
            if obs != rec["observation"]:
                problems.append(f"t={t} observation")
            if strs != rec["valid_actions"]:
                problems.append(f"t={t} valid_actions")
            if true_predicates(state) != rec["true_predicates"]:
                problems.append(f"t={t} true_predicates")
            mine = [sfx_json(e) for e in state.special_effects]
            ref = rec["special_effects"]
            if len(mine) != len(ref) or not all(sfx_matches(a, b) for a, b in zip(mine, ref)):
                problems.append(f"t={t} special_effects")
            if bool(done) != rec["done"]:
                problems.append(f"t={t} done")
        name = os.path.relpath(f, trace_dir)
        if problems:
            bad += 1
            print(f"  MISMATCH {name}: {', '.join(problems[:6])}{' ...' if len(problems) > 6 else ''}")
        else:
            print(f"  ok {name} ({len(trace['steps'])} steps)")
    print(f"golden traces: {len(files) - bad}/{len(files)} replay identically in Robotouille's env "
          f"({steps} steps; observation, valid actions, true predicates, special effects, done)")
    return {"traces": len(files), "identical": len(files) - bad, "steps": steps}


def pct(sorted_samples, p):
    if not sorted_samples:
        return 0
    import math
    rank = math.ceil(p / 100.0 * len(sorted_samples))
    return sorted_samples[min(max(rank, 1), len(sorted_samples)) - 1]


def summary(samples):
    s = sorted(samples)
    return {
        "n": len(s),
        "mean_ns": statistics.fmean(s) if s else 0.0,
        "p50_ns": pct(s, 50),
        "p99_ns": pct(s, 99),
        "max_ns": s[-1] if s else 0,
    }


def fmt(ns):
    return f"{ns / 1e6:.3f} ms" if ns >= 1e6 else f"{ns / 1e3:.1f} us"


def replay_walks(peer, walk_file, max_walks):
    with open(walk_file) as f:
        doc = json.load(f)
    walks = doc["walks"][: max_walks or None]
    env_ns, state_ns, lookup_ns = [], [], []
    mismatches = 0
    total = 0
    for w in walks:
        env, _ = peer.make_env(w["instance_file"])
        obs = None
        for text in w["actions"]:
            t0 = time.perf_counter_ns()
            action = lookup(env.current_state, text)
            t1 = time.perf_counter_ns()
            obs, _, done, _ = env.step([action])
            t2 = time.perf_counter_ns()
            lookup_ns.append(t1 - t0)
            env_ns.append(t2 - t1)
            total += 1
        want = w.get("final_observation")
        if want is not None and obs is not None and obs != want:
            mismatches += 1
            print(f"  final observation differs: {w['task']}_{w['seed']} walk {w['walk']}")
    # Second pass: State.step alone.
    for w in walks:
        env, _ = peer.make_env(w["instance_file"])
        state = env.current_state
        for text in w["actions"]:
            action = lookup(state, text)
            t0 = time.perf_counter_ns()
            state.step([action])
            state_ns.append(time.perf_counter_ns() - t0)
    res = {
        "walks": len(walks),
        "steps": total,
        "final_observation_mismatches": mismatches,
        "env_step": summary(env_ns),
        "state_step": summary(state_ns),
        "valid_actions_lookup": summary(lookup_ns),
    }
    print(f"replayed {len(walks)} walks, {total} steps; final observations differing from Rust: {mismatches}")
    for k, label in [("env_step", "env.step (State.step + observation text)"),
                     ("state_step", "State.step only"),
                     ("valid_actions_lookup", "get_valid_actions_and_str (lookup)")]:
        s = res[k]
        print(f"  {label}: n {s['n']} | mean {fmt(s['mean_ns'])} | p50 {fmt(s['p50_ns'])} | "
              f"p99 {fmt(s['p99_ns'])} | max {fmt(s['max_ns'])}")
    return res


def module_versions():
    """Versions of the real (not stubbed) third-party modules the import chain loaded."""
    out = {}
    for name in ["gym", "numpy", "omegaconf", "yaml"]:
        m = sys.modules.get(name)
        if m is not None and not isinstance(m, _StubModule):
            out[name] = getattr(m, "__version__", "?")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", default=os.environ.get("ROBOTOUILLE_SRC"), help="Robotouille source checkout")
    ap.add_argument("--instances-dir", required=True, help="folder holding instances/<cat>/<task>_<seed>.json")
    ap.add_argument("--domain", help="domain JSON (default: <src>/domain/robotouille.json)")
    ap.add_argument("--check-traces", help="golden trace folder to verify against")
    ap.add_argument("--walks", help="walk file from `sim_bench walk --actions-out`")
    ap.add_argument("--max-walks", type=int, default=0, help="replay only the first N walks (0: all)")
    ap.add_argument("--json-out", help="write the results here")
    args = ap.parse_args()
    if not args.src:
        raise SystemExit("give --src or set ROBOTOUILLE_SRC")
    instances_dir = os.path.abspath(args.instances_dir)
    walks = os.path.abspath(args.walks) if args.walks else None
    traces = os.path.abspath(args.check_traces) if args.check_traces else None
    json_out = os.path.abspath(args.json_out) if args.json_out else None
    domain = os.path.abspath(args.domain) if args.domain else None
    peer = Peer(args.src, instances_dir, domain)
    calls_at_import = len(STUB_CALLS)
    print(f"python {platform.python_version()} | PYTHONHASHSEED={os.environ.get('PYTHONHASHSEED', 'random')}")
    print(f"STUBS (not installed, not needed to step): {', '.join(peer.stubbed) or 'none'}")
    result = {"python": platform.python_version(), "src": os.path.abspath(args.src),
              "stubbed_modules": peer.stubbed, "versions": module_versions()}
    ok = True
    if traces:
        result["golden_traces"] = check_traces(peer, traces)
        t = result["golden_traces"]
        ok = t["traces"] > 0 and t["identical"] == t["traces"]
        result["traces_identical"] = ok
    if walks:
        result["walks"] = replay_walks(peer, walks, args.max_walks)
        ok = ok and result["walks"]["final_observation_mismatches"] == 0
    used = STUB_CALLS[calls_at_import:]
    result["stub_calls_after_import"] = sorted(set(used))
    if used:
        ok = False
        print(f"STUBS CALLED AFTER IMPORT (results invalid): {', '.join(sorted(set(used)))}")
    if json_out:
        with open(json_out, "w") as f:
            json.dump(result, f, indent=2)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
