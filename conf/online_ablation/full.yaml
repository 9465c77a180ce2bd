# @package _global_
# Nothing removed: the online preset as it is (experiment=online), the row every ablation is read against.
