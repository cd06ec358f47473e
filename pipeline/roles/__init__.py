"""What the paper asks the LLM: one request builder and reply schema per role (assistance, planner,
removal, termination, subgoal, rating), and the prompt forms that fit them to a backend's context.

``requests`` builds each role's LLMRequest, ``schemas`` holds their JSON schemas, ``forms`` the text
forms of the clusters and the fitting. The transports in pipeline.llm import nothing from here.
"""
