"""`python tests/helpers/without_torch.py -m MODULE ARGS...`: runs MODULE as `python -m` would, in a process where
`import torch` fails, as on a host that has no torch (the nodes of the deployed stack do not need it)."""
import importlib.abc
import runpy
import sys


class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r} (this host has no torch)", name=name)
        return None


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] != "-m":
        sys.exit("usage: without_torch.py -m MODULE [ARGS...]")
    sys.meta_path.insert(0, NoTorch())
    module = sys.argv[2]
    sys.argv = [module, *sys.argv[3:]]
    runpy.run_module(module, run_name="__main__", alter_sys=True)
