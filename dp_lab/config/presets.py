"""The named recipes: one :class:`~dp_lab.config.schema.Config` per task, observation and backbone.

CPU presets first: ``get_preset("cpu")`` is the course's default. Each comment says what the recipe
is for and what it measured; ``python -m dp_lab train --config NAME`` trains one, and
``--set field=value`` adjusts it (:func:`~dp_lab.config.overrides.with_overrides`).
"""

from __future__ import annotations

from .schema import CAMERAS, PROPRIO, Config, DataConfig, HorizonConfig, ModelConfig, ObsConfig, TrainConfig, TransformerConfig, UnetConfig

__all__ = ["PRESETS", "get_preset"]

PRESETS: dict[str, Config] = {
    # The course's default: a low-dim Lift policy that trains in minutes on a 2-core CPU.
    "cpu": Config(name="cpu"),
    # Lift from low-dim obs: a U-Net 4x smaller than "cpu" trains 4x faster per step on 2 cores
    # (2,000 steps in about 4 minutes) and ships as a 2.7 MiB checkpoint.
    "lift_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                          train=TrainConfig(num_steps=2000), name="lift_lowdim"),
    # Lift from the two cameras plus proprioception; batch 64, as images cost ~10x more per sample.
    # A smaller U-Net keeps the shipped checkpoint at a few MiB and the step time on the encoders.
    # T_a = 4: re-planning every 4 steps lets the image policy correct a slipping grasp sooner; on
    # selection seeds it beat T_a = 8 (20/20 vs 19/20; 49/50 vs 44/50 later on the evaluation seeds).
    "lift_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                         horizon=HorizonConfig(n_action_steps=4),
                         obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                         train=TrainConfig(batch_size=64, num_steps=2000, warmup_steps=100), name="lift_image"),
    # Lift on dp_lab's myCobot 280 (dp_lab.robots): the lift_lowdim recipe on the other robot.
    "mycobot_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                             train=TrainConfig(num_steps=2000), data=DataConfig(task="Lift", robot="MyCobot"),
                             name="mycobot_lowdim"),
    # Stack from low-dim obs (both cubes' poses and the gripper): the lift_lowdim network, trained twice
    # as long, since a Stack demo is twice as long and has four stages.
    "stack_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                           train=TrainConfig(num_steps=4000), data=DataConfig(task="Stack"), name="stack_lowdim"),
    # Stack from the two cameras plus proprioception: the lift_image network on Stack data. 3,000 steps
    # gave 68% (at T_a = 4); 6,000 gave 90%. T_a = 4 was chosen on study seeds, as for Lift.
    "stack_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                          horizon=HorizonConfig(n_action_steps=4),
                          obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                          train=TrainConfig(batch_size=64, num_steps=6000, warmup_steps=100),
                          data=DataConfig(task="Stack"), name="stack_image"),
    # PickPlaceCan (the paper's "Can") from low-dim obs (the can's pose and the gripper): the
    # stack_lowdim network; a demo is 1.7x a Stack demo's length and has as many stages. 4,000 steps
    # gave 60% on the evaluation seeds, 6,000 86%, 9,000 (15 minutes on 2 quiet cores) 98% at T_a = 4.
    "can_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                         train=TrainConfig(num_steps=9000), data=DataConfig(task="PickPlaceCan"), name="can_lowdim"),
    # PickPlaceCan from the two cameras plus proprioception: the stack_image network and horizon, with
    # the steps that fit a 30-minute budget on 2 cores in bf16 when the machine is at its slowest
    # (0.18-0.33 s a step measured on the same data on the same day). It took 26.4 minutes and reached
    # 78% on the evaluation seeds at T_a = 4 (the low-dim policy: 98%). The shipped can_image is this
    # recipe given the hour (--set train.num_steps=11000 train.snapshot_every=2000; 58.9 minutes in bf16,
    # its curve level from 8,000 steps), its step-11,000 snapshot: 48/50, its record.
    "can_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                        horizon=HorizonConfig(n_action_steps=4),
                        obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                        train=TrainConfig(batch_size=64, num_steps=5000, warmup_steps=100),
                        data=DataConfig(task="PickPlaceCan"), name="can_image"),
    # NutAssemblySquare (the paper's "Square") from low-dim obs (the nut's pose and the gripper): the
    # same network; 10,000 steps (34 minutes measured on 2 cores, 5 of them shared with an evaluation):
    # 38/50, still rising. The shipped square_lowdim is the step-20,000 snapshot (49 minutes, 47/50) of
    # this recipe planned for 30,000 steps (--set train.num_steps=30000 train.snapshot_every=5000
    # train.precision=fp32): its record.
    "square_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                            train=TrainConfig(num_steps=10000), data=DataConfig(task="NutAssemblySquare"),
                            name="square_lowdim"),
    # NutAssemblySquare from the two cameras plus proprioception: the can_image recipe, and 7,000 steps,
    # about 40 minutes at the slowest rate measured on Can (0.33 s a step), inside the 60-minute budget.
    # The machine ran faster: 27.7 minutes, and 16% on the evaluation seeds (the 10,000-step low-dim policy: 76%).
    "square_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                           horizon=HorizonConfig(n_action_steps=4),
                           obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                           train=TrainConfig(batch_size=64, num_steps=7000, warmup_steps=100),
                           data=DataConfig(task="NutAssemblySquare"), name="square_image"),
    # Lift from low-dim obs with the transformer (DP-T) in place of the U-Net: a network of about the
    # lift_lowdim U-Net's size (4 layers of width 128: 1.2M parameters against 1.4M), with the paper's
    # DP-T optimiser (betas 0.9/0.95, weight decay 1e-3 on its Linear and attention weights only, the
    # paper's attention dropout 0.3) and the same 2,000-step CPU budget and peak lr as lift_lowdim.
    "lift_lowdim_transformer": Config(model=ModelConfig(backbone="transformer"),
                                      transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                      train=TrainConfig(num_steps=2000, betas=(0.9, 0.95)),
                                      name="lift_lowdim_transformer"),
    # Stack from low-dim obs with the same transformer and DP-T optimiser as lift_lowdim_transformer,
    # and the stack_lowdim step count.
    "stack_lowdim_transformer": Config(model=ModelConfig(backbone="transformer"),
                                       transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                       train=TrainConfig(num_steps=4000, betas=(0.9, 0.95)),
                                       data=DataConfig(task="Stack"), name="stack_lowdim_transformer"),
    # Lift from the two cameras plus proprioception with the transformer: lift_image's encoders,
    # horizon and batch, lift_lowdim_transformer's network and DP-T optimiser (the design study's image cell).
    "lift_image_transformer": Config(model=ModelConfig(backbone="transformer"),
                                     transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                     horizon=HorizonConfig(n_action_steps=4),
                                     obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                                     train=TrainConfig(batch_size=64, num_steps=2000, warmup_steps=100, betas=(0.9, 0.95)),
                                     name="lift_image_transformer"),
    # Push-T (dp_lab.sim.tasks.pusht) from states: the agent's position and the T's eight corners, the
    # paper's horizons at 10 Hz (T_o = 2, T_p = 16, T_a = 8) and the lift_lowdim network.
    "pusht_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                           obs=ObsConfig(lowdim_keys=("agent_pos", "block_keypoints")),
                           train=TrainConfig(num_steps=6000), data=DataConfig(task="PushT"), name="pusht_lowdim"),
    # Push-T from the overhead camera (96 px, randomly cropped to 84 as the paper does) and the agent's
    # position: the lift_image network with T_a = 8 at 10 Hz, batch 64; 6,500 steps fit the hour
    # on 2 cores (49 min on the AVX2 EPYC, 0.45 s a step).
    "pusht_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                          obs=ObsConfig(lowdim_keys=("agent_pos",), image_keys=("overhead_image",), crop_size=84),
                          train=TrainConfig(batch_size=64, num_steps=6500, warmup_steps=100),
                          data=DataConfig(task="PushT"), name="pusht_image"),
    # The paper's network and learning rate (Chi et al. 2023, CNN-based, 65.8M parameters at D_a = 7).
    "paper": Config(unet=UnetConfig(down_dims=(256, 512, 1024)),
                    train=TrainConfig(lr=1e-4, warmup_steps=500, num_steps=100_000), name="paper"),
}


def get_preset(name: str) -> Config:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]
