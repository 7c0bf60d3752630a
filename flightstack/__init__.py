"""The on-board side: estimator, controllers, guidance, parameters. Never imports sim."""
