"""The nominal vehicle above the plant seam: the spec the baseline, the ECBF and the normalizers
know (`spec`), its YAML/JSON files (`files`), and its identification from a black-box FMU
(`identify`)."""
