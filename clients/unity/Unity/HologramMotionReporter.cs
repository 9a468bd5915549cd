// Selection by dragging: each frame, records where the draggable holograms of every drawn path
// are, and sends the frames in batches with ReportHologramMotion. The server selects the path
// whose holograms moved more than the session's motion threshold between two frames (or reports
// AMBIGUOUS when several did), and the selected path is highlighted.
//
// The holograms of a path are points sampled along its LineRenderer, whose object the operator
// grabs and drags (give it a collider and a manipulation handler, e.g. MRTK's ObjectManipulator).
// The positions are Unity world coordinates, sent as WORLD frames: the server maps them through
// the session's handedness and calibration and measures the motion in the robot's base frame.

using System.Collections.Generic;
using Holoplan.V1;
using UnityEngine;
using PbVector3 = Holoplan.V1.Vector3;

/// <summary>Batches hologram frames of the drawn paths and reports them to the server.</summary>
[RequireComponent(typeof(CandidatePathsView))]
public sealed class HologramMotionReporter : MonoBehaviour
{
    [Tooltip("Seconds between batches (a batch holds at most 600 frames).")]
    public float batchPeriodS = 0.25f;
    [Tooltip("Holograms sampled along each path (at most 64).")]
    public int hologramsPerPath = 8;
    public Color selectedColor = Color.cyan;

    private CandidatePathsView view;
    private readonly List<HologramFrame> pending = new List<HologramFrame>();
    private float lastSentS;
    private bool sending;

    private void Awake() => view = GetComponent<CandidatePathsView>();

    private void Update()
    {
        if (view.Plan == null || view.Lines.Count == 0)
        {
            return;
        }
        var frame = new HologramFrame
        {
            TimeS = Time.realtimeSinceStartupAsDouble,
            Frame = Frame.World, // Unity world coordinates, like the waypoints they were drawn from
        };
        foreach (var entry in view.Lines)
        {
            var paths = new PathHolograms { CandidateId = entry.Key };
            LineRenderer line = entry.Value;
            int n = Mathf.Min(hologramsPerPath, line.positionCount, 64);
            for (int k = 0; k < n; k++)
            {
                int i = n == 1 ? 0 : k * (line.positionCount - 1) / (n - 1);
                // The line's points are local to its object, so they follow it when it is dragged.
                UnityEngine.Vector3 p = line.transform.TransformPoint(line.GetPosition(i));
                paths.PositionsM.Add(new PbVector3 { X = p.x, Y = p.y, Z = p.z });
            }
            frame.Paths.Add(paths);
        }
        if (pending.Count < 600)
        {
            pending.Add(frame);
        }
        if (!sending && Time.realtimeSinceStartup - lastSentS >= batchPeriodS)
        {
            Send();
        }
    }

    private async void Send()
    {
        sending = true;
        lastSentS = Time.realtimeSinceStartup;
        var request = new ReportHologramMotionRequest { SessionId = view.SessionId };
        request.Frames.AddRange(pending);
        pending.Clear();
        try
        {
            var answer = await view.Connection.Client.ReportHologramMotionAsync(request);
            foreach (var e in answer.Events)
            {
                if (e.Kind == SelectionEventKind.Selected)
                {
                    Highlight(e.Selection.CandidateId);
                }
                else if (e.Kind == SelectionEventKind.Ambiguous)
                {
                    Debug.Log($"holoplan: ambiguous drag ({string.Join(", ", e.MovedCandidateIds)}): {e.Message}");
                }
            }
        }
        catch (Grpc.Core.RpcException e)
        {
            Debug.LogError($"holoplan: ReportHologramMotion: {e.StatusCode}: {e.Status.Detail}");
        }
        finally
        {
            sending = false;
        }
    }

    private void Highlight(string candidateId)
    {
        if (view.Lines.TryGetValue(candidateId, out var line))
        {
            line.startColor = line.endColor = selectedColor;
            Debug.Log($"holoplan: selected {candidateId} by dragging it");
            var ghost = GetComponent<RobotGhostView>();
            if (ghost != null)
            {
                _ = ghost.PlayPreview(candidateId); // the ghost robot along the chosen path
            }
        }
    }
}
