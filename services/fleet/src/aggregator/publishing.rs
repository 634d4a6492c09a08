//! What the aggregator tells the fleet after merges: the map's changed tiles (`map/update`),
//! the cells that flipped between free and occupied (`map/changes`) and each robot's pose
//! correction (`robot/<id>/pose`).

use super::Aggregator;
use proto::{MapUpdate, keys};
use service_cores::change_objects::SeenAt;
use transport::Session;
use transport::publish;

impl Aggregator {
    /// Publishes the tiles changed since the last update, if any, in messages of at most
    /// [`proto::MAX_TILES_PER_MESSAGE`] tiles; a put that fails is logged and counted (those
    /// tiles go out again with the next change, and every snapshot has them).
    pub(super) async fn publish_update(&mut self, session: &Session) {
        let (tiles, seen) = self.merging.take_dirty_tiles_seen();
        let grid_config = self.merging.state().merged.config;
        let changed = self.changes.changes(&tiles, &seen, &grid_config);
        self.publish_changes(session, changed).await;
        for chunk in tiles.chunks(proto::MAX_TILES_PER_MESSAGE) {
            let update = MapUpdate {
                fleet: self.fleet().to_owned(),
                seq: self.update_seq,
                resolution_m: self.merging.state().merged.config.resolution_m,
                tiles: chunk.to_vec(),
            };
            if let Err(e) = publish(session, &keys::map_update(self.fleet()), &update).await {
                self.report.publish_errors += 1;
                tracing::error!(error = %e, "map update: the put failed");
                continue;
            }
            self.update_seq += 1;
            self.report.map_updates_published += 1;
        }
        self.publish_pose_corrections(session).await;
    }

    /// Publishes the cells that flipped between free and occupied (`map/changes`), in messages
    /// of at most [`proto::MAX_CELL_CHANGES_PER_MESSAGE`]; a put that fails is logged and
    /// counted (those changes are not sent again: the map updates and snapshots hold the map).
    async fn publish_changes(&mut self, session: &Session, changed: Vec<(proto::CellChange, SeenAt)>) {
        self.report.map_cells_changed = self.changes.cells_changed;
        let named = self.objects.add(&changed);
        if let Some(log) = &mut self.change_log
            && let Err(e) = log.append(&named)
        {
            tracing::error!(error = %format!("{e:#}"), "changes.csv: cannot append; changed objects only in the report from here");
            self.change_log = None;
        }
        self.report.name_changed_objects(named);
        let changed: Vec<proto::CellChange> = changed.into_iter().map(|(c, _)| c).collect();
        let merged = &self.merging.state().merged;
        (self.report.laser_dropped_cells, self.report.camera_dropped_cells) =
            (merged.laser_changes, merged.camera_changes);
        for chunk in changed.chunks(proto::MAX_CELL_CHANGES_PER_MESSAGE) {
            let changes = proto::MapChanges {
                fleet: self.fleet().to_owned(),
                seq: self.report.map_changes_published,
                resolution_m: self.merging.state().merged.config.resolution_m,
                stamp_ns: crate::now_ns(),
                cells: chunk.to_vec(),
            };
            if let Err(e) = publish(session, &keys::map_changes(self.fleet()), &changes).await {
                self.report.publish_errors += 1;
                tracing::error!(error = %e, "map changes: the put failed");
                continue;
            }
            self.report.map_changes_published += 1;
        }
    }

    /// Tells each robot merged since the last period where the map has it (its latest merged
    /// scan; `service_cores::pose_correction`); a put that fails is logged and counted (the
    /// next period sends a newer one).
    async fn publish_pose_corrections(&mut self, session: &Session) {
        let fleet = self.fleet().to_owned();
        let due = service_cores::pose_correction::corrections_due(
            self.merging.state(),
            &fleet,
            &mut self.corrections_published,
        );
        for correction in due {
            let key = keys::pose_correction(&fleet, &correction.robot_id);
            if let Err(e) = publish(session, &key, &correction).await {
                self.report.publish_errors += 1;
                tracing::error!(key, error = %e, "pose correction: the put failed");
                continue;
            }
            self.report.pose_corrections_published += 1;
        }
    }
}
