"""The judge: a target's frame against the expected frame — validation, metrics, the
policy and its profiles, the statistical test, the verdict. It never renders."""
