"""Write ``chain<n>.yaml`` for each order given: the chain of ``chain_plants.py`` at tau =
0.02 s, 20 s, with every per-step array at its order (docs/own-plant.md).

    python chain_orders.py 2 4 6 [--k 5] [--eps 0.05]
"""

import argparse

import yaml


def chain_params(n: int, k: float = 5.0, eps: float = 0.05) -> dict:
    """The flat parameters of the chain of order n (the paper's method and the predictor's
    declared basis), each n-sized array at n (n - 1 for g and eps)."""
    return {"n": n, "plant": f"chain_plants:chain{n}", "x0": [0.5] + [0.0] * (n - 1),
            "duration": 20.0, "tau.offset": 0.02, "omega_init": "alpha", "k": [k] * n,
            "h": [2.0] * n, "g": [1.0] * (n - 1), "Lambda": [0.01] * n, "sigma": [5.0] * n,
            "p": [8.0] * n, "l": [20.0] * n, "eps": [eps] * (n - 1),
            "predictor.basis": "declared", "predictor.k": [3.0] * n,
            "predictor.eps": [0.02] * (n - 1)}


def as_params_file(flat: dict) -> dict:
    """``{"/**": {"ros__parameters": ...}}`` with dotted names nested, as ROS 2 reads them."""
    tree: dict = {}
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split(".")
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = value
    return {"/**": {"ros__parameters": tree}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("orders", type=int, nargs="+")
    parser.add_argument("--k", type=float, default=5.0, help="every k_i (default 5)")
    parser.add_argument("--eps", type=float, default=0.05, help="every eps_i (default 0.05)")
    args = parser.parse_args()
    for n in args.orders:
        with open(f"chain{n}.yaml", "w", encoding="utf-8") as stream:
            yaml.safe_dump(as_params_file(chain_params(n, args.k, args.eps)), stream)
        print(f"wrote chain{n}.yaml")


if __name__ == "__main__":
    main()
