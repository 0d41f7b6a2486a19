# A lone comma outside a flow collection: yaml-cpp 0.7's YAML::LoadAll never returns on it (found
# by fuzz_config, docs/fuzzing.md).
,
