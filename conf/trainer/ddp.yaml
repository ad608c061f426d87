# Several processes with Lightning's DDP. ddp_spawn, not ddp: inside a Hydra multirun each `ddp` process
# would re-run the script and re-resolve ${now:...}.
defaults:
  - default
strategy: ddp_spawn
devices: 2
