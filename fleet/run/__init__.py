"""Running a scenario: the run session (``session``: prepare, fly), the lockstep world
(``lockstep``), the hosts (in-process, ``processes``), the agent node (``node``), its
process (``agent_process``) and the agents' setup (``agents``)."""
