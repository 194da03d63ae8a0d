"""What a robot needs to run a trained team: the task spec, the omega rules, bundles (load, verify, write),
the ONNX runtime agent, the joint-state codec and the scene description. numpy and safetensors only: importable
with torch (and MuJoCo) absent, so an agent host installs `moma-ac[agent]` (tests/deploy/test_torch_free.py)."""
