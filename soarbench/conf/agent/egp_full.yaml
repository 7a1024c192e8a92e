# eGP-SARSA(lambda) with full look-ahead (paper sections 4-5): energy-weighted exploration.
# The schema's AgentConfig defaults are this agent; a preset holds only what differs from them.
name: egp_full
