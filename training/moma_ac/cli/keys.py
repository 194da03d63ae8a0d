"""moma-keys: the keys of a stack. `sign-key` makes an Ed25519 key pair that signs bundles (moma-export --sign
KEY; nodes trust its .pub); `keystore` makes one HMAC key per node (every message that changes what the robot does
carries a tag from its sender's key); `share` copies the keys one host needs (its nodes' own and those of the
senders they check) out of a keystore. Every key file is written mode 0600 and never replaced.
`moma-keys sign-key --out DIR [--name NAME]`; `moma-keys keystore [BUNDLE] --out DIR [--nodes NODE,...]`;
`moma-keys share KEYSTORE --nodes NODE,... --out DIR` (each subcommand's --help says more)."""
from __future__ import annotations

import argparse
from pathlib import Path

from moma_ac.cli.common import run_cli
from moma_ac.util.errors import MomaError


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-keys", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="{sign-key,keystore,share}",
                           help="what to make")
    s = sub.add_parser("sign-key", help="an Ed25519 key pair for signing bundles",
                       description="Write DIR/NAME.key (private, mode 0600: keep it off the robots) and DIR/NAME.pub "
                                   "(give it to the nodes: their trusted_keys).")
    s.add_argument("--out", required=True, metavar="DIR", help="directory to write the key pair into")
    s.add_argument("--name", default="moma-signing", help="file name of the pair, without .key/.pub (default: %(default)s)")
    k = sub.add_parser("keystore", help="one message key per node",
                       description="Write DIR/<node>.key for every node (mode 0600, directory 0700).")
    k.add_argument("bundle", nargs="?", metavar="BUNDLE", help="derive the nodes from this bundle's agent count "
                   "(sim, agent_<i>_policy for each agent, trainer, dashboard, moma_pref, moma_cli_publisher)")
    k.add_argument("--out", required=True, metavar="DIR", help="keystore directory to write")
    k.add_argument("--nodes", metavar="NODE,...", help="comma-separated node names (instead of, or added to, BUNDLE's)")
    h = sub.add_parser("share", help="the keys one host needs, copied from a keystore",
                       description="Copy into DIR the keys of NODES (to tag what they send) and of every sender they "
                                   "check (a policy node: sim, trainer, moma_cli_publisher; the sim: every node).")
    h.add_argument("keystore", metavar="KEYSTORE", help="the keystore directory (moma-keys keystore)")
    h.add_argument("--nodes", required=True, metavar="NODE,...", help="the nodes this host runs, comma-separated")
    h.add_argument("--out", required=True, metavar="DIR", help="directory to write the share into")
    args = p.parse_args(argv)
    if args.command == "sign-key":
        return sign_key(args)
    if args.command == "keystore":
        return keystore(args)
    return share(args)


def _nodes(text: str | None) -> list[str]:
    return [n.strip() for n in (text or "").split(",") if n.strip()]


def sign_key(args) -> int:
    from moma_ac.deploy import signing

    private, public = signing.write_key_pair(args.out, args.name)
    kid = signing.key_id(signing.load_private_key(private).public_key())
    print(f"wrote {private} (private, mode 0600) and {public} (key_id {kid}); sign with moma-export BUNDLE --sign "
          f"{private}")
    return 0


def keystore(args) -> int:
    from moma_ac.deploy import auth, bundle

    nodes = []
    if args.bundle:
        nodes = auth.keystore_nodes(len(bundle.read_manifest(args.bundle)["agents"]))
    nodes += [n for n in _nodes(args.nodes) if n not in nodes]
    if not nodes:
        raise MomaError("moma-keys keystore: name the nodes (--nodes sim,agent_0_policy,...) or a BUNDLE")
    written = auth.write_keystore(args.out, nodes)
    print(f"wrote {len(written)} keys into {args.out}: {', '.join(p.stem for p in written)}")
    return 0


def share(args) -> int:
    from moma_ac.deploy import auth

    written = auth.write_share(args.keystore, _nodes(args.nodes), args.out)
    print(f"wrote {Path(args.out)}: {', '.join(p.stem for p in written)}")
    return 0


def cli() -> None:
    run_cli("moma-keys", main)


if __name__ == "__main__":
    cli()
