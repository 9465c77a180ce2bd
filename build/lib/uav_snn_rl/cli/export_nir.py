"""``uav-snn-export-nir checkpoint=PATH [out=policy.nir] [form=lif|exact]``: a trained spiking actor as NIR."""

from __future__ import annotations

import sys

from uav_snn_rl.export.nir_export import USAGE, MissingDependencyError, export_checkpoint, require_nir


def parse_args(argv: list[str]) -> dict:
    known = {"checkpoint": None, "out": "policy.nir", "form": "lif"}
    args = dict(known)
    for tok in argv:
        key, sep, value = tok.partition("=")
        key = key.lstrip("-").replace("-", "_")
        if not sep or key not in known:
            raise ValueError(f"unknown argument {tok!r} ({USAGE})")
        args[key] = value
    if not args["checkpoint"]:
        raise ValueError(f"checkpoint=PATH is required ({USAGE})")
    return args


def main(argv: list[str] | None = None) -> None:
    from uav_snn_rl.checkpoint import CheckpointError

    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        print(USAGE)
        return
    try:
        require_nir()
        args = parse_args(argv)
        path = export_checkpoint(args["checkpoint"], args["out"], args["form"])
    except (MissingDependencyError, ValueError, CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
