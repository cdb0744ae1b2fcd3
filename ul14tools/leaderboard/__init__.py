"""The leaderboard: validated result entries per data set, rendered as Markdown and static HTML."""
