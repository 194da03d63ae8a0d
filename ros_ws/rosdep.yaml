# rosdep keys for what ros/rosdistro does not define (its rosdep/python.yaml has no safetensors, plotly or mcap;
# checked 2026-08): pip packages, named as rosdistro names pip keys (python3-<name>-pip). Register this file once:
#   echo "yaml file://$PWD/ros_ws/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-moma.list && rosdep update
# moma_ac is this repository's training/ library, not on PyPI: install it first (pip install "./training[agent,ros]"
# on an agent host, "./training[all]" for the sim and trainer); rosdep then finds moma-ac installed.
moma_ac:
  debian:
    pip:
      packages: [moma-ac]
  ubuntu:
    pip:
      packages: [moma-ac]
python3-safetensors-pip:
  debian:
    pip:
      packages: [safetensors]
  ubuntu:
    pip:
      packages: [safetensors]
python3-plotly-pip:
  debian:
    pip:
      packages: [plotly]
  ubuntu:
    pip:
      packages: [plotly]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
