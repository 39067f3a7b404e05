"""The main job: queries -> labels -> reward models -> alignment -> evaluation -> report, from
the shipped pi_raw and ensemble, every stage resumable."""
