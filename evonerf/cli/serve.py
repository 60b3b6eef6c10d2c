"""`evonerf serve`: the decluttering service a robot talks to over HTTP (`evonerf.service`, `evonerf.client`)."""

from __future__ import annotations

import argparse
import ipaddress
import os
from pathlib import Path

from configs import InputError
from evonerf.config import Config

COMMAND = ("serve",)
GROUP_HELP = ""
HELP = "the decluttering service: sessions of an evolving NeRF + Rad-Net over HTTP, kept across restarts"
SECTIONS = ("service", "nerf", "evolve", "heightmap", "predict", "planner", "grasps", "declutter")

TOKEN_ENV = "EVONERF_TOKEN"
"""environment variable read for the token when --token is not given (it then stays out of `ps`)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback; others need a token)")
    parser.add_argument("--port", type=int, default=8000, help="port to bind (default 8000)")
    parser.add_argument(
        "--state-dir",
        dest="out",
        metavar="DIR",
        type=Path,
        required=True,
        help="folder of the sessions; a restart resumes them",
    )
    parser.add_argument("--token", help=f"every request must carry it (default: ${TOKEN_ENV})")
    parser.add_argument("--checkpoint", type=Path, help="Rad-Net checkpoint (default: the one shipped with radnet)")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def run(args: argparse.Namespace, config: Config) -> None:
    import uvicorn

    from evonerf.cli.declutter import load_radnet
    from evonerf.service.app import Service, create_app

    token = args.token or os.environ.get(TOKEN_ENV) or None
    if not is_loopback(args.host) and token is None:
        raise InputError(f"--host {args.host} is reachable from other machines: give --token (or ${TOKEN_ENV})")
    if not 0 <= args.port < 65536:
        raise InputError(f"--port must be in 0..65535, got {args.port}")
    service = Service(args.out, config, load_radnet(args.checkpoint, config.device), token)
    print(f"evonerf serve: http://{args.host}:{args.port} (API docs at /docs), sessions in {args.out}", flush=True)
    uvicorn.run(create_app(service), host=args.host, port=args.port, log_level="warning")
