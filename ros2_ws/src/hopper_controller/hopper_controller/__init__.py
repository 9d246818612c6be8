"""policy_node and the bag recorder."""
