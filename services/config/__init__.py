"""Configuration of the firmware port: RobotConfig, AppConfig, ConfigService (lib/config)."""
