"""KMP fit: a KMP on N reference points plus its mean on N phases, per source tree and against a peer.

    python benchmarks/kmp_fit.py [ROOT ...] [--sizes 100 200 500] [--rounds 4] [--repeats 20] [--no-peer]

The reference distributions (GMM/GMR on 8 generated approach demonstrations, D = 3, N phases) are computed
once with this tree and given to every worker, so only the KMP is timed: ``KMP(ReferenceDistribution(...))``
then ``predict_mean`` on N uniform phases, ``time.perf_counter_ns`` around both. Worker subprocesses alternate
between the trees (each ROOT first on ``sys.path``; default: this tree) and, when ``lc_ns_kmp`` imports, the
LC-NS-KMP peer (``LC_NS_KMP(3, N, lambda, lambda, 1 / (2 l^2)).predict(phases, s, mu, Sigma)``: its fit and
mean in one call, the same kernel and lambda; OMP_NUM_THREADS=1 as our BLAS). Reported per worker and N:
median and p99 over every sample of every round (ms), the ratio of medians to the last ROOT, and how far each
mean is from the last ROOT's (0 = the same bits). ``run.py --only kmp_fit`` runs this tree and the peer in
one process.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parents[1]
#: The KMP's defaults (l, lambda), which the peer is given too.
LENGTH_SCALE = 0.07
REGULARIZATION = 0.1


def reference_data(sizes: tuple[int, ...]) -> dict[str, np.ndarray]:
    """phases (N,), means (N, 3), covariances (N, 3, 3) per N, keyed "s{N}", "mu{N}", "sigma{N}"."""
    from sctqp.demos import make_approach_demonstrations
    from sctqp.learning import fit_reference_distribution

    demos = make_approach_demonstrations(8, rng=np.random.default_rng(0))
    out: dict[str, np.ndarray] = {}
    for n in sizes:
        ref = fit_reference_distribution(demos, n_phases=n, rng=np.random.default_rng(1))
        out[f"s{n}"], out[f"mu{n}"], out[f"sigma{n}"] = ref.phases, ref.means, ref.covariances
    return out


def fit_and_mean(kind: str) -> Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """fit(s (N,), mu (N, D), Sigma (N, D, D), phases (Q,)) -> mean (Q, D): this process's sctqp, or the
    peer (``kind="peer"``, which predicts at as many phases as it has reference points)."""
    if kind == "peer":
        import lc_ns_kmp

        def peer(s: np.ndarray, mu: np.ndarray, sigma: np.ndarray, phases: np.ndarray) -> np.ndarray:
            gamma = 1.0 / (2.0 * LENGTH_SCALE**2)  # its kernel is exp(-gamma (s - s')^2)
            model = lc_ns_kmp.LC_NS_KMP(mu.shape[1], s.shape[0], REGULARIZATION, REGULARIZATION, gamma)
            return model.predict(phases[:, None], s[:, None], mu, sigma)

        return peer
    from sctqp.learning import KMP, ReferenceDistribution

    def ours(s: np.ndarray, mu: np.ndarray, sigma: np.ndarray, phases: np.ndarray) -> np.ndarray:
        return KMP(ReferenceDistribution(s, mu, sigma)).predict_mean(phases)

    return ours


def time_fits(
    fit: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    data: dict[str, np.ndarray],
    sizes: tuple[int, ...],
    repeats: int,
) -> dict[str, dict[str, object]]:
    """Per N: the samples (ms) of ``repeats`` fits + means after 3 warm-up calls, and the mean (N, D)."""
    out: dict[str, dict[str, object]] = {}
    for n in sizes:
        s, mu, sigma = data[f"s{n}"], data[f"mu{n}"], data[f"sigma{n}"]
        phases = np.linspace(0.0, 1.0, n)
        for _ in range(3):
            mean = fit(s, mu, sigma, phases)
        samples = []
        for _ in range(repeats):
            start = time.perf_counter_ns()
            fit(s, mu, sigma, phases)
            samples.append((time.perf_counter_ns() - start) / 1e6)
        out[str(n)] = {"samples_ms": samples, "mean": np.asarray(mean).tolist()}
    return out


def summary(samples_ms: list[float]) -> dict[str, float]:
    return {"median_ms": float(np.median(samples_ms)), "p99_ms": float(np.percentile(samples_ms, 99))}


def peer_available() -> bool:
    try:
        import lc_ns_kmp  # noqa: F401
    except ImportError:
        return False
    return True


def _worker(kind: str, data_path: Path, sizes: tuple[int, ...], repeats: int) -> None:
    if kind != "peer":
        sys.path.insert(0, kind)
        import sctqp

        if not Path(sctqp.__file__).resolve().is_relative_to(Path(kind).resolve()):
            raise SystemExit(f"sctqp imported from {sctqp.__file__}, not from {kind}")
    data = dict(np.load(data_path))
    print(json.dumps(time_fits(fit_and_mean(kind), data, sizes, repeats)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="*", type=Path, help="source trees (hold sctqp/); default: this one")
    parser.add_argument("--sizes", nargs="+", type=int, default=[100, 200, 500])
    parser.add_argument("--rounds", type=int, default=4, help="worker runs per tree, alternating")
    parser.add_argument("--repeats", type=int, default=20, help="timed fits per N and run")
    parser.add_argument("--no-peer", action="store_true", help="leave LC-NS-KMP out")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    sizes = tuple(args.sizes)
    if args.worker:
        _worker(args.worker, args.data, sizes, args.repeats)
        return
    sys.path.insert(0, str(HERE))
    roots = [str(r.resolve()) for r in args.roots] or [str(HERE)]
    kinds = roots + ([] if args.no_peer or not peer_available() else ["peer"])
    if "peer" not in kinds and not args.no_peer:
        print("lc_ns_kmp is not importable: the peer is left out (pip install lc-ns-kmp)")
    results: dict[str, dict[str, list[float]]] = {k: {str(n): [] for n in sizes} for k in kinds}
    means: dict[str, dict[str, np.ndarray]] = {}
    common = ["--sizes", *map(str, sizes), "--repeats", str(args.repeats)]
    with tempfile.TemporaryDirectory() as tmp:
        data_path = Path(tmp) / "references.npz"
        np.savez(data_path, **reference_data(sizes))
        for index in range(args.rounds):
            for kind in kinds if index % 2 == 0 else kinds[::-1]:
                command = [sys.executable, str(Path(__file__).resolve()), "--worker", kind]
                command += ["--data", str(data_path), *common]
                out = subprocess.run(command, check=True, capture_output=True, text=True, cwd=tmp)
                runs = json.loads(out.stdout.strip().splitlines()[-1])
                for n, run in runs.items():
                    results[kind][n].extend(run["samples_ms"])
                    means.setdefault(kind, {})[n] = np.array(run["mean"])
                medians = ", ".join(f"N={n} {np.median(r['samples_ms']):.2f}" for n, r in runs.items())
                print(f"round {index} {kind}: median ms {medians}", flush=True)
    last = roots[-1]
    report: dict[str, object] = {}
    for kind in kinds:
        rows = {}
        for n in map(str, sizes):
            row: dict[str, object] = summary(results[kind][n])
            row["median_over_last_root"] = row["median_ms"] / float(np.median(results[last][n]))
            row["max_abs_mean_difference_to_last_root"] = float(np.abs(means[kind][n] - means[last][n]).max())
            row["mean_sha256"] = hashlib.sha256(means[kind][n].tobytes()).hexdigest()[:16]
            rows[f"N={n}"] = row
        report[kind] = rows
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
