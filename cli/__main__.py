"""``python -m dsec_replay_cli``: the same entry point as the console script."""

from dsec_replay_cli.entry import main

main()
