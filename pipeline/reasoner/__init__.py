"""The rule-based reasoner (not an LLM): answers every role geometrically from the shape prior,
behind the LLM interface. The LLM registry (pipeline.llm) offers it as 'rule' by module path only.

It sits above pipeline.planner, pipeline.subgoal, pipeline.prior and pipeline.roles.
"""
