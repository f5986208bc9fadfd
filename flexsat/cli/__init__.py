"""The command line (``flexsat``)."""
