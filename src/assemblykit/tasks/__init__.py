"""Tasks: experiments wiring data, models, evaluation and control together."""
