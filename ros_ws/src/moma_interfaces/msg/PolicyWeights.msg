# One agent's policy weights, sent to that agent alone on agent_<i>/policy_weights (reliable, transient_local,
# depth 1): a whole bundle's manifest and this agent's safetensors file, so a node on another host, with no
# shared filesystem, verifies and loads them exactly as it would the bundle's files.
std_msgs/Header header   # stamp: when it was published
string source            # where the weights come from (the bundle path or run on the sender's host), for logs
uint32 agent             # the agent index they are for
string manifest_json     # the bundle's manifest.json (format, version, task, network, every agent's entry)
string sha256            # sha256 of safetensors; must equal the manifest entry's
uint8[] safetensors      # agent_<agent>.safetensors, byte for byte
